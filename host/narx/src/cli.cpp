// `lancio train narx` (narx_train.hpp cli_train).
#include <cmath>
#include <fstream>
#include <iterator>
#include <ostream>
#include <stdexcept>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "lancio/host/narx_train.hpp"

namespace lancio::narx {

host::ExitCode cli_train(const std::string& data, const std::string& out_path, const TrainOptions& options,
                         bool json, std::ostream& out, std::ostream& err, const std::string& init_model) {
  try {
    dataset::DatasetReader reader(data);
    err << reader.report().warning;
    if (reader.trials().empty())
      throw std::runtime_error(fmt::format("{}: no readable kept trial to train on", data));
    TrainOptions o = options;
    o.dt_s = static_cast<double>(reader.info().dt_us) * 1e-6;
    if (!init_model.empty()) {
      std::ifstream f(init_model, std::ios::binary);
      if (!f) throw std::runtime_error(fmt::format("cannot open {}", init_model));
      std::vector<std::uint8_t> b((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
      auto m = std::make_unique<model::Model>();
      model::ModelError e;
      if (!model::parse(b, *m, e))
        throw std::runtime_error(fmt::format("{}: bad model: {} {}", init_model, e.field, e.reason));
      if (m->kind != model::Kind::narx)
        throw std::runtime_error(fmt::format("{}: not a NARX model", init_model));
      if (m->dt_us != reader.info().dt_us)
        throw std::runtime_error(fmt::format("{}: model step {} us differs from the data's {} us", init_model,
                                             m->dt_us, reader.info().dt_us));
      o.init = std::make_shared<const NarxNet>(NarxNet::from_model(*m));
      o.hidden = o.init->hidden();
      o.ny = o.init->ny();
      o.nu = o.init->nu();
      o.command_integral = o.init->command_integral();
    }
    if (!o.progress) o.progress = &err;
    TrainReport rep;
    const NarxNet net = train_narx(reader.trials(), o, &rep);
    const auto m = net.to_model_ptr();
    std::vector<std::uint8_t> bytes(model::serialized_size(*m));
    if (bytes.empty() || model::serialize(*m, bytes) != bytes.size())
      throw std::runtime_error("the trained model does not pass the model check (non-finite weights?)");
    {
      std::ofstream f(out_path, std::ios::binary | std::ios::trunc);
      f.write(reinterpret_cast<const char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
      f.close();
      if (!f) throw std::runtime_error(fmt::format("cannot write {}", out_path));
    }
    const std::uint64_t fp = model::fingerprint(*m);
    if (json) {
      nlohmann::json j;
      j["model"] = out_path;
      j["fingerprint"] = fmt::format("{:016x}", fp);
      j["hidden"] = o.hidden;
      j["ny"] = o.ny;
      j["nu"] = o.nu;
      j["command_integral"] = o.command_integral;
      j["weights"] = net.parameter_count();
      j["trials"] = reader.trials().size();
      j["open_epochs"] = rep.open_epochs;
      j["open_train_mse"] = rep.open_train_mse;
      j["open_val_mse"] =
          std::isnan(rep.open_val_mse) ? nlohmann::json(nullptr) : nlohmann::json(rep.open_val_mse);
      j["open_stop"] = rep.stop_reason_open;
      j["closed_epochs"] = rep.closed_epochs;
      j["closed_train_mse"] = rep.closed_train_mse;
      j["closed_val_mse"] =
          std::isnan(rep.closed_val_mse) ? nlohmann::json(nullptr) : nlohmann::json(rep.closed_val_mse);
      j["closed_stop"] = rep.stop_reason_closed;
      j["seconds"] = rep.seconds;
      out << j.dump(2) << '\n';
    } else {
      out << fmt::format(
          "{}: NARX hidden {} ny {} nu {}{} ({} weights), fingerprint {:016x}\n"
          "open loop: {} epochs ({}), train mse {:.4g}, val mse {:.4g} (normalised)\n"
          "closed loop: {} epochs ({}), train mse {:.4g}, val mse {:.4g}; {:.1f} s\n",
          out_path, o.hidden, o.ny, o.nu, o.command_integral ? " + command integral" : "",
          net.parameter_count(), fp, rep.open_epochs, rep.stop_reason_open, rep.open_train_mse,
          rep.open_val_mse, rep.closed_epochs,
          rep.stop_reason_closed.empty() ? "skipped" : rep.stop_reason_closed, rep.closed_train_mse,
          rep.closed_val_mse, rep.seconds);
    }
    return host::ExitCode::ok;
  } catch (const std::exception& e) {
    err << "error: " << e.what() << '\n';
    return host::ExitCode::refused;
  }
}

}  // namespace lancio::narx
