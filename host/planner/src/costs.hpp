#pragma once
// Internal to lancio::planner: the objectives behind reach_objective / throw_objective.
#include <memory>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "lancio/common/robot.hpp"
#include "lancio/host/planner.hpp"

namespace lancio::planner {

// Shared by the planners (planner.cpp).
// A refusal (PlanRefused), or with force a warning in the result.
void refuse_or_warn(bool force, const std::string& message, Solve& solve);
nlohmann::json solve_json(const Solve& s);
std::string nlopt_result_name(int nlopt_result);
// A velocity-mode plan of the commands U and the predicted palm Y (no release).
std::unique_ptr<plan::Plan> plan_of(const RowMatrix& U, const RowMatrix& Y, const Vec3& target,
                                    std::uint64_t fingerprint);

// Variables x (joint-major, knot or per-step values in deg/s) <-> commands U (K x 7).
class Parametrisation {
 public:
  Parametrisation(int steps, int knots, const robot::PerArmJoint<bool>& joints, const Vec7& bound);
  int variables() const { return static_cast<int>(joints_.size()) * n_; }
  int per_joint() const { return n_; }
  const std::vector<int>& joints() const { return joints_; }
  double bound_of_variable(int i) const { return bound_[static_cast<std::size_t>(i / n_)]; }
  RowMatrix commands(const std::vector<double>& x) const;
  // dL/dU (K x 7) -> dL/dx.
  void pull_back(const RowMatrix& dU, std::vector<double>& grad) const;

 private:
  int steps_ = 0, n_ = 0;
  Eigen::MatrixXd B_;
  std::vector<int> joints_;
  std::vector<double> bound_;  // per planned joint
};

// Quadratic penalties (planner.hpp "Costs"): the integrated joints beyond the soft limits minus the margin,
// and the predicted palm's Y outside the safety zone minus the margin. zone_penalty adds into dY.
double joint_penalty(const RowMatrix& U, const Limits& limits, RowMatrix* dU);
double zone_penalty(const RowMatrix& Y, const Limits& limits, RowMatrix& dY);
// Penalty on the predicted palm speed above max_speed (m/s), Y(-1) = start (the setup palm); adds into dY.
double speed_penalty(const RowMatrix& Y, const Vec3& start, double max_speed, RowMatrix& dY);

struct CostParts {
  double task = 0, zone = 0, joint = 0, smoothness = 0, speed = 0;
};

class PlanObjective : public Objective {
 public:
  PlanObjective(ForwardModel& model, const CommonOptions& options, double beta, const Vec7& bound);
  int variables() const override { return param_.variables(); }
  double evaluate(const std::vector<double>& x, std::vector<double>* grad) override;
  RowMatrix commands_of(const std::vector<double>& x) const override { return param_.commands(x); }
  const Parametrisation& parametrisation() const { return param_; }
  const CostParts& last_parts() const { return last_; }
  int evaluations() const { return evaluations_; }
  ForwardModel& model() { return model_; }

 protected:
  // The task term of the trajectory; adds its gradient into dY (K x 3, zeroed by the caller).
  virtual double task_cost(const RowMatrix& Y, RowMatrix& dY) = 0;

  ForwardModel& model_;
  CommonOptions options_;
  double beta_ = 0;
  Parametrisation param_;
  CostParts last_;
  int evaluations_ = 0;
};

class ReachObjective final : public PlanObjective {
 public:
  ReachObjective(ForwardModel& model, const ReachOptions& o, double beta, const Vec7& bound)
      : PlanObjective(model, o, beta, bound), target_(o.target) {}

 private:
  double task_cost(const RowMatrix& Y, RowMatrix& dY) override;
  Vec3 target_;
};

class ThrowObjective final : public PlanObjective {
 public:
  ThrowObjective(ForwardModel& model, const ThrowOptions& o, double beta, const Vec7& bound);
  struct Best {
    int step = -1;
    double d2 = 0, t = 0;
    Vec3 b{}, v{}, d_b{}, d_v{};
  };
  Best best_step(const RowMatrix& Y) const;  // the leave step with the closest parabola
  int first_leave_step() const { return first_; }
  int last_leave_step() const { return last_step_; }
  int shift_steps() const { return shift_steps_; }

 private:
  double task_cost(const RowMatrix& Y, RowMatrix& dY) override;
  ThrowOptions throw_;
  int delay_steps_ = 0, shift_steps_ = 0, first_ = 1, last_step_ = 0;
};

}  // namespace lancio::planner
