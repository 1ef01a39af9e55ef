#include "lancio/host/learning_cli.hpp"

#include <ostream>

#include "lancio/host/dataset.hpp"
#include "lancio/host/eval.hpp"

namespace lancio::host {

LearningCommands::LearningCommands(CLI::App& app) {
  dataset_ =
      app.add_subcommand("dataset", "babbling datasets: info, CSV export, train/test split, merge, repair");
  dataset_->require_subcommand(1);
  info_ =
      dataset_->add_subcommand("info",
                               "summarise a dataset (trials kept/discarded, ranges, unreadable records, torn "
                               "tail); exit 1 if records had to be skipped");
  info_->add_option("FILE", file_, "dataset file")->required()->check(CLI::ExistingFile);
  info_->add_flag("--allow-skipped", allow_skipped_, "exit 0 even when unreadable records were skipped");
  repair_ = dataset_->add_subcommand(
      "repair",
      "move unreadable records and a torn tail aside (FILE.unreadable-at-OFFSET), keep every readable one");
  repair_->add_option("FILE", file_, "dataset file")->required()->check(CLI::ExistingFile);
  export_ = dataset_->add_subcommand("export-csv", "one CSV row per step: trial,index,step,t,kept,u0..u6,q0..q6,x,y,z");
  export_->add_option("FILE", file_, "dataset file")->required()->check(CLI::ExistingFile);
  export_->add_option("--out", csv_, "CSV file to write")->required();
  split_ = dataset_->add_subcommand("split", "split the kept trials into train and test datasets (by trial, seeded)");
  split_->add_option("FILE", file_, "dataset file")->required()->check(CLI::ExistingFile);
  split_->add_option("--train", train_path_, "training dataset to write")->required();
  split_->add_option("--test", test_path_, "test dataset to write")->required();
  split_->add_option("--ratio", ratio_, "fraction of trials for training")->check(CLI::Range(0.0, 1.0));
  split_->add_option("--seed", seed_, "shuffle seed");
  merge_ = dataset_->add_subcommand("merge", "concatenate datasets of the same step (e.g. babbling sessions with other settings)");
  merge_->add_option("FILES", merge_inputs_, "dataset files, in order")->required()->expected(2, -1)->check(CLI::ExistingFile);
  merge_->add_option("--out", merge_out_, "dataset to write (must not exist)")->required();

  train_ = app.add_subcommand("train", "train a forward model from a dataset");
  train_->require_subcommand(1);
  train_narx_ = train_->add_subcommand("narx", "NARX: open-loop then closed-loop Levenberg-Marquardt");
  auto& o = train_options_;
  train_narx_->add_option("--data", data_, "training dataset")->required()->check(CLI::ExistingFile);
  train_narx_->add_option("--out", out_, "model file to write (LNCM)")->required();
  train_narx_->add_option("--hidden", o.hidden, "hidden units")->check(CLI::Range(1, 64));
  train_narx_->add_option("--ny", o.ny, "output delays (0: no output feedback; needs --command-integral)")
      ->check(CLI::Range(0, 8));
  train_narx_->add_option("--nu", o.nu, "input delays")->check(CLI::Range(1, 8));
  train_narx_->add_option("--epochs", o.epochs, "open-loop LM epochs (max)")->check(CLI::NonNegativeNumber);
  train_narx_->add_option("--cl-epochs", o.cl_epochs, "closed-loop LM epochs (max), 0 to skip")
      ->check(CLI::NonNegativeNumber);
  train_narx_->add_option("--cl-horizon", o.cl_horizon, "closed-loop window, steps")->check(CLI::Range(2, 100000));
  train_narx_->add_option("--cl-stride", o.cl_stride, "closed-loop windows start every N steps")
      ->check(CLI::Range(1, 100000));
  train_narx_->add_option("--val-ratio", o.val_ratio, "validation trials for early stopping")
      ->check(CLI::Range(0.0, 0.9));
  train_narx_->add_option("--patience", o.patience, "validation failures before stopping")->check(CLI::PositiveNumber);
  train_narx_->add_option("--max-samples", o.max_samples, "open loop: at most N samples per epoch (0 all)");
  train_narx_->add_option("--seed", o.seed, "initialisation / validation split seed");
  train_narx_->add_option("--init", init_, "start from this NARX model (e.g. --epochs 0: closed loop only)")
      ->check(CLI::ExistingFile);
  train_narx_->add_flag("--command-integral", o.command_integral,
                        "add the command integral (the commanded joint displacement) to the regressors: needed when "
                        "the arm moves far from the setup posture, e.g. throws");
  train_narx_->add_option("--threads", o.threads, "worker threads (0: all cores); the results do not depend on it")
      ->check(CLI::NonNegativeNumber);

  eval_ = app.add_subcommand("eval", "one-step and free-run palm error of a model on a dataset (firmware kernel)");
  eval_->add_option("--model", model_, "model file (LNCM, NARX or LSTM)")->required()->check(CLI::ExistingFile);
  eval_->add_option("--data", data_, "dataset (its kept trials are evaluated)")->required()->check(CLI::ExistingFile);
  eval_->add_option("--plot-trials", plot_trials_, "trial indices to plot, e.g. 1,2")->delimiter(',');
  eval_->add_option("--plot-dir", plot_dir_, "where the SVG plots go (default .)");
}

std::optional<int> LearningCommands::run(bool json, std::ostream& out, std::ostream& err) {
  if (*info_) return dataset::cli_info(file_, json, out, err, allow_skipped_);
  if (*repair_) return dataset::cli_repair(file_, out, err);
  if (*export_) return dataset::cli_export_csv(file_, csv_, out, err);
  if (*merge_) return dataset::cli_merge(merge_inputs_, merge_out_, out, err);
  if (*split_) return dataset::cli_split(file_, train_path_, test_path_, ratio_, seed_, out, err);
  if (*train_narx_) return narx::cli_train(data_, out_, train_options_, json, out, err, init_);
  if (*eval_) return eval::cli_eval(model_, data_, json, plot_trials_, plot_dir_, out, err);
  return std::nullopt;
}

}  // namespace lancio::host
