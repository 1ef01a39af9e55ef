#include "lancio/host/eval.hpp"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <memory>
#include <ostream>
#include <stdexcept>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "lancio/common/inference.hpp"

namespace lancio::eval {
namespace {

double dist_mm(const Vec3& a, const Vec3& b) {
  const double dx = a[0] - b[0], dy = a[1] - b[1], dz = a[2] - b[2];
  return 1000.0 * std::sqrt(dx * dx + dy * dy + dz * dz);
}

std::unique_ptr<model::Predictor> bind(const model::Model& m) {
  auto p = std::make_unique<model::Predictor>();
  model::ModelError why;
  if (!p->configure(m, &why))
    throw std::invalid_argument(fmt::format("model refused by the kernel: {} {}", why.field, why.reason));
  return p;
}

nlohmann::json stats_json(const ErrorStats& s) {
  return {{"samples", s.samples}, {"mean_mm", s.mean_mm}, {"p95_mm", s.p95_mm}, {"max_mm", s.max_mm}};
}

}  // namespace

ErrorStats stats_of(std::vector<double> e) {
  ErrorStats s;
  s.samples = e.size();
  if (e.empty()) return s;
  double sum = 0;
  for (double v : e) sum += v;
  s.mean_mm = sum / static_cast<double>(e.size());
  std::sort(e.begin(), e.end());
  s.max_mm = e.back();
  // Nearest rank: the smallest value with at least 95 % of the samples at or below it.
  const auto rank = static_cast<std::size_t>(std::ceil(0.95 * static_cast<double>(e.size())));
  s.p95_mm = e[std::max<std::size_t>(rank, 1) - 1];
  return s;
}

std::vector<Vec3> free_run(const model::Model& m, const dataset::Trial& t) {
  auto p = bind(m);
  std::vector<Vec3> out;
  if (t.steps.empty()) return out;
  p->reset(t.steps[0].palm, model::Command{});
  for (std::size_t k = 0; k + 1 < t.steps.size(); ++k) out.push_back(p->step(t.steps[k].command));
  return out;
}

std::vector<Vec3> one_step(const model::Model& m, const dataset::Trial& t) {
  auto p = bind(m);
  std::vector<Vec3> out;
  if (t.steps.empty()) return out;
  p->reset(t.steps[0].palm, model::Command{});
  for (std::size_t k = 0; k + 1 < t.steps.size(); ++k)
    out.push_back(p->step(t.steps[k].command, t.steps[k].palm));
  return out;
}

EvalResult evaluate(const model::Model& m, const std::vector<dataset::Trial>& trials, std::uint32_t dt_us) {
  EvalResult r;
  r.kind = m.kind == model::Kind::lstm ? "lstm" : "narx";
  r.trials = trials.size();
  const double dt = dt_us * 1e-6;
  struct Spec {
    const char* name;
    double seconds;
  };
  const Spec specs[] = {{"0.5s", 0.5}, {"1s", 1.0}, {"2s", 2.0}, {"trial", 0.0}};
  std::vector<std::vector<double>> pooled(4), at_end(4);
  std::vector<double> one, peak_errors, peak_speeds;
  const bool narx = m.kind == model::Kind::narx;
  for (const auto& t : trials) {
    const auto fr = free_run(m, t);
    r.predictions += fr.size();
    // fr[k] predicts steps[k + 1]; the velocity at step k (1 <= k, k + 1 < size) from k - 1 and k + 1, with
    // the predicted palm at step 0 the measured one (the free run starts there).
    auto measured = [&](std::size_t k) { return t.steps[k].palm; };
    auto predicted = [&](std::size_t k) { return k == 0 ? t.steps[0].palm : fr[k - 1]; };
    auto velocity = [&](const auto& palm, std::size_t k) {
      Vec3 v;
      for (int a = 0; a < 3; ++a) v[a] = (palm(k + 1)[a] - palm(k - 1)[a]) / (2 * dt);
      return v;
    };
    auto norm = [](const Vec3& v) { return std::sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]); };
    std::size_t fastest = 0;
    double fastest_speed = 0;
    for (std::size_t k = 1; k + 1 < t.steps.size() && k < fr.size(); ++k)
      if (const double s = norm(velocity(measured, k)); s > fastest_speed) fastest_speed = s, fastest = k;
    if (fastest > 0 && fastest_speed >= PeakVelocity::kFastTrialMS) {
      const Vec3 vm = velocity(measured, fastest), vp = velocity(predicted, fastest);
      peak_errors.push_back(norm({vp[0] - vm[0], vp[1] - vm[1], vp[2] - vm[2]}));
      peak_speeds.push_back(fastest_speed);
    }
    for (std::size_t i = 0; i < 4; ++i) {
      const std::size_t n =
          specs[i].seconds > 0 ? static_cast<std::size_t>(std::lround(specs[i].seconds / dt)) : fr.size();
      const std::size_t upto = std::min(n, fr.size());
      for (std::size_t k = 0; k < upto; ++k) pooled[i].push_back(dist_mm(fr[k], t.steps[k + 1].palm));
      if (fr.size() >= n && n > 0) at_end[i].push_back(dist_mm(fr[n - 1], t.steps[n].palm));
    }
    if (narx) {
      const auto os = one_step(m, t);
      for (std::size_t k = 0; k < os.size(); ++k) one.push_back(dist_mm(os[k], t.steps[k + 1].palm));
    }
  }
  for (std::size_t i = 0; i < 4; ++i) {
    Window w;
    w.name = specs[i].name;
    w.seconds = specs[i].seconds;
    w.steps = specs[i].seconds > 0 ? static_cast<int>(std::lround(specs[i].seconds / dt)) : 0;
    w.pooled = stats_of(std::move(pooled[i]));
    w.at_end = stats_of(std::move(at_end[i]));
    r.free_run.push_back(w);
  }
  if (narx) r.one_step = stats_of(std::move(one));
  if (!peak_errors.empty()) {
    PeakVelocity& pv = r.peak_velocity;
    pv.trials = peak_errors.size();
    double s2 = 0;
    for (const double e : peak_errors) s2 += e * e;
    pv.rms_m_s = std::sqrt(s2 / static_cast<double>(pv.trials));
    std::sort(peak_errors.begin(), peak_errors.end());
    std::sort(peak_speeds.begin(), peak_speeds.end());
    auto at = [](const std::vector<double>& v, double q) {
      return v[std::min(v.size() - 1, static_cast<std::size_t>(q * static_cast<double>(v.size() - 1) + 0.5))];
    };
    pv.median_m_s = at(peak_errors, 0.5);
    pv.p90_m_s = at(peak_errors, 0.9);
    pv.max_m_s = peak_errors.back();
    pv.speed_median_m_s = at(peak_speeds, 0.5);
  }
  return r;
}

void write_svg(const std::filesystem::path& path, const dataset::Trial& t, const std::vector<Vec3>& pred,
               std::uint32_t dt_us, const std::string& title) {
  const double dt = dt_us * 1e-6;
  const int W = 900, panel_h = 220, top = 40, left = 80, right = 20, gap = 30;
  const int H = top + 3 * panel_h + 2 * gap + 40;
  std::string s = fmt::format(
      "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{}\" height=\"{}\" viewBox=\"0 0 {} {}\" "
      "font-family=\"sans-serif\" font-size=\"12\">\n<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n"
      "<text x=\"{}\" y=\"22\" font-size=\"15\">{}</text>\n",
      W, H, W, H, left, title);
  const double t_end = static_cast<double>(t.steps.size() > 1 ? t.steps.size() - 1 : 1) * dt;
  const char* names[] = {"x", "y", "z"};
  for (int a = 0; a < 3; ++a) {
    const int y0 = top + a * (panel_h + gap);
    double lo = INFINITY, hi = -INFINITY;
    for (const auto& st : t.steps) lo = std::min(lo, st.palm[a]), hi = std::max(hi, st.palm[a]);
    for (const auto& p : pred)
      if (std::isfinite(p[a])) lo = std::min(lo, p[a]), hi = std::max(hi, p[a]);
    if (!(hi > lo)) lo -= 0.001, hi += 0.001;
    const double pad = 0.05 * (hi - lo);
    lo -= pad, hi += pad;
    const double pw = W - left - right;
    auto X = [&](double tt) { return left + pw * tt / t_end; };
    auto Y = [&](double v) { return y0 + panel_h * (1.0 - (v - lo) / (hi - lo)); };
    s += fmt::format("<rect x=\"{}\" y=\"{}\" width=\"{}\" height=\"{}\" fill=\"none\" stroke=\"#888\"/>\n",
                     left, y0, pw, panel_h);
    for (int g = 0; g <= 4; ++g) {
      const double v = lo + (hi - lo) * g / 4.0;
      s += fmt::format("<text x=\"{}\" y=\"{:.1f}\" text-anchor=\"end\">{:.4f}</text>\n", left - 4, Y(v) + 4,
                       v);
      const double tt = t_end * g / 4.0;
      s += fmt::format("<text x=\"{:.1f}\" y=\"{}\" text-anchor=\"middle\">{:.2f} s</text>\n", X(tt),
                       y0 + panel_h + 14, tt);
    }
    s += fmt::format("<text x=\"12\" y=\"{}\" font-size=\"14\">{} (m)</text>\n", y0 + panel_h / 2, names[a]);
    std::string actual, predicted;
    for (std::size_t k = 0; k < t.steps.size(); ++k)
      actual += fmt::format("{:.1f},{:.1f} ", X(static_cast<double>(k) * dt), Y(t.steps[k].palm[a]));
    predicted += fmt::format("{:.1f},{:.1f} ", X(0), Y(t.steps.empty() ? 0 : t.steps[0].palm[a]));
    for (std::size_t k = 0; k < pred.size(); ++k)
      if (std::isfinite(pred[k][a]))
        predicted += fmt::format("{:.1f},{:.1f} ", X(static_cast<double>(k + 1) * dt), Y(pred[k][a]));
    s += fmt::format("<polyline fill=\"none\" stroke=\"#1f77b4\" stroke-width=\"1.5\" points=\"{}\"/>\n",
                     actual);
    s += fmt::format(
        "<polyline fill=\"none\" stroke=\"#d62728\" stroke-width=\"1.5\" stroke-dasharray=\"6,3\" "
        "points=\"{}\"/>\n",
        predicted);
  }
  const int ly = H - 14;
  s += fmt::format(
      "<line x1=\"{0}\" y1=\"{1}\" x2=\"{2}\" y2=\"{1}\" stroke=\"#1f77b4\" stroke-width=\"2\"/><text "
      "x=\"{3}\" "
      "y=\"{4}\">actual</text>\n<line x1=\"{5}\" y1=\"{1}\" x2=\"{6}\" y2=\"{1}\" stroke=\"#d62728\" "
      "stroke-width=\"2\" stroke-dasharray=\"6,3\"/><text x=\"{7}\" y=\"{4}\">predicted (free run)</text>\n",
      left, ly - 4, left + 30, left + 36, ly, left + 110, left + 140, left + 146);
  s += "</svg>\n";
  std::ofstream f(path);
  f << s;
  f.close();
  if (!f) throw std::runtime_error(fmt::format("cannot write {}", path.string()));
}

std::unique_ptr<model::Model> load_model(const std::filesystem::path& path) {
  std::ifstream f(path, std::ios::binary);
  if (!f) throw std::runtime_error(fmt::format("cannot open model {}", path.string()));
  std::vector<std::uint8_t> b((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
  auto m = std::make_unique<model::Model>();
  model::ModelError e;
  if (!model::parse(b, *m, e))
    throw std::runtime_error(fmt::format("{}: bad model: {} {}{}", path.string(), e.field, e.reason,
                                         e.index >= 0 ? fmt::format(" (index {})", e.index) : std::string()));
  return m;
}

std::string to_json(const EvalResult& r) {
  nlohmann::json j;
  j["kind"] = r.kind;
  j["trials"] = r.trials;
  j["predictions"] = r.predictions;
  j["one_step"] = r.one_step ? stats_json(*r.one_step) : nlohmann::json(nullptr);
  nlohmann::json fr = nlohmann::json::object();
  for (const auto& w : r.free_run)
    fr[w.name] = {{"seconds", w.seconds},
                  {"steps", w.steps},
                  {"pooled", stats_json(w.pooled)},
                  {"at_end", stats_json(w.at_end)}};
  j["free_run"] = fr;
  const PeakVelocity& pv = r.peak_velocity;
  j["peak_velocity"] = pv.trials == 0 ? nlohmann::json(nullptr)
                                      : nlohmann::json{{"trials", pv.trials},
                                                       {"min_peak_speed_m_s", PeakVelocity::kFastTrialMS},
                                                       {"rms_m_s", pv.rms_m_s},
                                                       {"median_m_s", pv.median_m_s},
                                                       {"p90_m_s", pv.p90_m_s},
                                                       {"max_m_s", pv.max_m_s},
                                                       {"speed_median_m_s", pv.speed_median_m_s}};
  return j.dump(2);
}

std::string to_text(const EvalResult& r) {
  std::string s = fmt::format("{} model on {} trials ({} predictions), palm error in mm (mean / p95 / max)\n",
                              r.kind, r.trials, r.predictions);
  if (r.one_step)
    s += fmt::format("  one step          {:8.3f} {:8.3f} {:8.3f}\n", r.one_step->mean_mm, r.one_step->p95_mm,
                     r.one_step->max_mm);
  for (const auto& w : r.free_run) {
    s += fmt::format("  free run {:<6}   {:8.3f} {:8.3f} {:8.3f}", w.name, w.pooled.mean_mm, w.pooled.p95_mm,
                     w.pooled.max_mm);
    if (w.steps > 0)
      s += fmt::format("   at {}: {:.3f} / {:.3f} / {:.3f} ({} trials)", w.name, w.at_end.mean_mm,
                       w.at_end.p95_mm, w.at_end.max_mm, w.at_end.samples);
    s += '\n';
  }
  const PeakVelocity& pv = r.peak_velocity;
  if (pv.trials > 0)
    s += fmt::format(
        "  palm velocity at the peak speed (free run, {} trials faster than {} m/s, median peak {:.2f} m/s): "
        "error "
        "rms {:.3f} m/s, median {:.3f}, p90 {:.3f}, max {:.3f}\n",
        pv.trials, PeakVelocity::kFastTrialMS, pv.speed_median_m_s, pv.rms_m_s, pv.median_m_s, pv.p90_m_s,
        pv.max_m_s);
  return s;
}

host::ExitCode cli_eval(const std::filesystem::path& model_path, const std::filesystem::path& data, bool json,
                        const std::vector<std::uint32_t>& plot_trials, const std::filesystem::path& plot_dir,
                        std::ostream& out, std::ostream& err) {
  try {
    const auto m = load_model(model_path);
    dataset::DatasetReader reader(data);
    err << reader.report().warning;
    if (reader.trials().empty())
      throw std::runtime_error(fmt::format("{}: no readable kept trial to evaluate on", data.string()));
    if (m->dt_us != reader.info().dt_us)
      err << fmt::format("warning: model step {} us differs from the dataset's {} us\n", m->dt_us,
                         reader.info().dt_us);
    const EvalResult r = evaluate(*m, reader.trials(), reader.info().dt_us);
    if (r.predictions == 0)
      throw std::runtime_error(
          fmt::format("{}: none of its {} kept trials is longer than the model's delays: nothing "
                      "to evaluate",
                      data.string(), reader.trials().size()));
    out << (json ? to_json(r) : to_text(r));
    if (json) out << '\n';
    if (!plot_trials.empty()) {
      const std::filesystem::path dir = plot_dir.empty() ? std::filesystem::path(".") : plot_dir;
      std::filesystem::create_directories(dir);
      for (std::uint32_t idx : plot_trials) {
        const auto it = std::find_if(reader.trials().begin(), reader.trials().end(),
                                     [idx](const dataset::Trial& t) { return t.meta.index == idx; });
        if (it == reader.trials().end()) {
          err << fmt::format("warning: no kept trial with index {} in {}\n", idx, data.string());
          continue;
        }
        const auto path = dir / fmt::format("trial_{}.svg", idx);
        write_svg(
            path, *it, free_run(*m, *it), reader.info().dt_us,
            fmt::format("trial {} ({}): palm, actual vs {} free run", idx, data.filename().string(), r.kind));
        err << "wrote " << path.string() << '\n';
      }
    }
    return host::ExitCode::ok;
  } catch (const std::exception& e) {
    err << "error: " << e.what() << '\n';
    return host::ExitCode::refused;
  }
}

}  // namespace lancio::eval
