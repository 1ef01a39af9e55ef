#include "lancio/host/learning_cli.hpp"

#include <ostream>

#include "lancio/host/dataset.hpp"
#include "lancio/host/eval.hpp"

namespace lancio::host {

void add_learning(Commands& commands, LearningArgs& a) {
  // The verbs: what each runs.
  auto info = [&a](const Context& c) {
    return dataset::cli_info(a.file, c.json, c.out, c.err, a.allow_skipped);
  };
  auto repair = [&a](const Context& c) { return dataset::cli_repair(a.file, c.out, c.err); };
  auto export_csv = [&a](const Context& c) { return dataset::cli_export_csv(a.file, a.csv, c.out, c.err); };
  auto merge = [&a](const Context& c) {
    return dataset::cli_merge(a.merge_inputs, a.merge_out, c.out, c.err);
  };
  auto split = [&a](const Context& c) {
    return dataset::cli_split(a.file, a.train_path, a.test_path, a.ratio, a.seed, c.out, c.err);
  };
  auto train_narx = [&a](const Context& c) {
    return narx::cli_train(a.data, a.out, a.train_options, c.json, c.out, c.err, a.init);
  };
  auto evaluate = [&a](const Context& c) {
    return eval::cli_eval(a.model, a.data, c.json, a.plot_trials, a.plot_dir, c.out, c.err);
  };

  CLI::App& root = commands.root();
  CLI::App* dataset =
      commands.group(root, "dataset", "babbling datasets: info, CSV export, train/test split, merge, repair");
  CLI::App* info_cmd =
      commands.add(*dataset, "info",
                   "summarise a dataset (trials kept/discarded, ranges, unreadable records, torn "
                   "tail); exit 1 if records had to be skipped",
                   info);
  info_cmd->add_option("FILE", a.file, "dataset file")->required()->check(CLI::ExistingFile);
  info_cmd->add_flag("--allow-skipped", a.allow_skipped, "exit 0 even when unreadable records were skipped");
  CLI::App* repair_cmd = commands.add(
      *dataset, "repair",
      "move unreadable records and a torn tail aside (FILE.unreadable-at-OFFSET), keep every readable one",
      repair);
  repair_cmd->add_option("FILE", a.file, "dataset file")->required()->check(CLI::ExistingFile);
  CLI::App* export_cmd =
      commands.add(*dataset, "export-csv",
                   "one CSV row per step: trial,index,step,t,kept,u0..u6,q0..q6,x,y,z", export_csv);
  export_cmd->add_option("FILE", a.file, "dataset file")->required()->check(CLI::ExistingFile);
  export_cmd->add_option("--out", a.csv, "CSV file to write")->required();
  CLI::App* split_cmd = commands.add(
      *dataset, "split", "split the kept trials into train and test datasets (by trial, seeded)", split);
  split_cmd->add_option("FILE", a.file, "dataset file")->required()->check(CLI::ExistingFile);
  split_cmd->add_option("--train", a.train_path, "training dataset to write")->required();
  split_cmd->add_option("--test", a.test_path, "test dataset to write")->required();
  split_cmd->add_option("--ratio", a.ratio, "fraction of trials for training")->check(CLI::Range(0.0, 1.0));
  split_cmd->add_option("--seed", a.seed, "shuffle seed");
  CLI::App* merge_cmd = commands.add(
      *dataset, "merge", "concatenate datasets of the same step (e.g. babbling sessions with other settings)",
      merge);
  merge_cmd->add_option("FILES", a.merge_inputs, "dataset files, in order")
      ->required()
      ->expected(2, -1)
      ->check(CLI::ExistingFile);
  merge_cmd->add_option("--out", a.merge_out, "dataset to write (must not exist)")->required();

  CLI::App* train = commands.group(root, "train", "train a forward model from a dataset");
  CLI::App* narx_cmd =
      commands.add(*train, "narx", "NARX: open-loop then closed-loop Levenberg-Marquardt", train_narx);
  auto& o = a.train_options;
  narx_cmd->add_option("--data", a.data, "training dataset")->required()->check(CLI::ExistingFile);
  narx_cmd->add_option("--out", a.out, "model file to write (LNCM)")->required();
  narx_cmd->add_option("--hidden", o.hidden, "hidden units")->check(CLI::Range(1, 64));
  narx_cmd->add_option("--ny", o.ny, "output delays (0: no output feedback; needs --command-integral)")
      ->check(CLI::Range(0, 8));
  narx_cmd->add_option("--nu", o.nu, "input delays")->check(CLI::Range(1, 8));
  narx_cmd->add_option("--epochs", o.epochs, "open-loop LM epochs (max)")->check(CLI::NonNegativeNumber);
  narx_cmd->add_option("--cl-epochs", o.cl_epochs, "closed-loop LM epochs (max), 0 to skip")
      ->check(CLI::NonNegativeNumber);
  narx_cmd->add_option("--cl-horizon", o.cl_horizon, "closed-loop window, steps")
      ->check(CLI::Range(2, 100000));
  narx_cmd->add_option("--cl-stride", o.cl_stride, "closed-loop windows start every N steps")
      ->check(CLI::Range(1, 100000));
  narx_cmd
      ->add_option("--cl-velocity-weight", o.derivatives.velocity,
                   "closed loop: also fit each step's change of the palm, weighted so (default 0)")
      ->check(CLI::Range(0.0, 1000.0));
  narx_cmd
      ->add_option("--cl-acceleration-weight", o.derivatives.acceleration,
                   "closed loop: also fit the palm's second difference (its acceleration), weighted so: what "
                   "a throw's landing moves with over the release delay (default 0)")
      ->check(CLI::Range(0.0, 1000.0));
  narx_cmd->add_option("--val-ratio", o.val_ratio, "validation trials for early stopping")
      ->check(CLI::Range(0.0, 0.9));
  narx_cmd->add_option("--patience", o.patience, "validation failures before stopping")
      ->check(CLI::PositiveNumber);
  narx_cmd->add_option("--max-samples", o.max_samples, "open loop: at most N samples per epoch (0 all)");
  narx_cmd->add_option("--seed", o.seed, "initialisation / validation split seed");
  narx_cmd->add_option("--init", a.init, "start from this NARX model (e.g. --epochs 0: closed loop only)")
      ->check(CLI::ExistingFile);
  narx_cmd->add_flag(
      "--command-integral", o.command_integral,
      "add the command integral (the commanded joint displacement) to the regressors: needed when "
      "the arm moves far from the setup posture, e.g. throws");
  narx_cmd
      ->add_option("--threads", o.threads, "worker threads (0: all cores); the results do not depend on it")
      ->check(CLI::NonNegativeNumber);

  CLI::App* eval_cmd = commands.add(
      root, "eval", "one-step and free-run palm error of a model on a dataset (firmware kernel)", evaluate);
  eval_cmd->add_option("--model", a.model, "model file (LNCM, NARX or LSTM)")
      ->required()
      ->check(CLI::ExistingFile);
  eval_cmd->add_option("--data", a.data, "dataset (its kept trials are evaluated)")
      ->required()
      ->check(CLI::ExistingFile);
  eval_cmd->add_option("--plot-trials", a.plot_trials, "trial indices to plot, e.g. 1,2")->delimiter(',');
  eval_cmd->add_option("--plot-dir", a.plot_dir, "where the SVG plots go (default .)");
}

}  // namespace lancio::host
