// ODE model of the iCub left arm. Geometry, masses and inertias: see hil/arm/README.md.
#include "lancio/sim/arm_world.hpp"

#include <algorithm>
#include <cassert>
#include <cmath>
#include <stdexcept>

#include "kinematics.hpp"
#include "ode_include.hpp"

namespace lancio::sim {
namespace {

using detail::kDeg;

// The arm's and the hand's stops, the hand's closed posture and the setup posture: lancio/common/robot.hpp.
constexpr const robot::PerArmJoint<double>& kArmLowerDeg = robot::kHardwareMinDeg;
constexpr const robot::PerArmJoint<double>& kArmUpperDeg = robot::kHardwareMaxDeg;
constexpr const robot::PerHandJoint<double>& kHandLowerDeg = robot::kHandMinDeg;
constexpr const robot::PerHandJoint<double>& kHandUpperDeg = robot::kHandMaxDeg;
constexpr const robot::PerHandJoint<double>& kHandClosedDeg = robot::kHandClosedDeg;

// Body k is moved by arm joint k and rigidly attached to DH frame k + 3. URDF masses (kg), mapped to the
// body each URDF link rides on: l_upper_arm is fixed to l_shoulder_3 in the URDF, so body 2 carries both.
constexpr robot::PerArmJoint<double> kLinkMass{0.115, 0.238, 0.359 + 0.747, 0.268, 0.636, 0.036, 0.248};
// Radius of the solid cylinder (or sphere, for segments shorter than kMinSegment) standing in for each link.
constexpr robot::PerArmJoint<double> kLinkRadius{0.030, 0.035, 0.030, 0.025, 0.025, 0.015, 0.030};
constexpr double kMinSegment = 0.02;  // m
constexpr double kGravity = 9.81;

constexpr double kWorldErp = 0.8;
constexpr double kWorldCfm = 1e-10;
constexpr double kStopErp = 0.8;
constexpr double kStopCfm = 1e-10;
constexpr double kCatchTorque = 1e6;  // Nm, the joint motor's authority when it lands a joint on a stop
constexpr double kStopSlack = 1e-5;   // rad past a stop that triggers a redo of the step
constexpr int kMaxRedo = 3;

class OdeLibrary {  // dInitODE2/dCloseODE are reference counted by ODE itself.
 public:
  OdeLibrary() {
    if (dInitODE2(0) == 0) throw std::runtime_error("ArmWorld: dInitODE2 failed");
    dAllocateODEDataForThread(dAllocateMaskAll);
  }
  ~OdeLibrary() { dCloseODE(); }
  OdeLibrary(const OdeLibrary&) = delete;
  OdeLibrary& operator=(const OdeLibrary&) = delete;
};

void set_pose(dBodyID b, const Eigen::Matrix3d& r, const Eigen::Vector3d& p) {
  dMatrix3 m;
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) m[i * 4 + j] = r(i, j);
    m[i * 4 + 3] = 0.0;
  }
  dBodySetRotation(b, m);
  dBodySetPosition(b, p.x(), p.y(), p.z());
  dBodySetLinearVel(b, 0, 0, 0);
  dBodySetAngularVel(b, 0, 0, 0);
}

Eigen::Vector3d vec(const dReal* v) {
  return {v[0], v[1], v[2]};
}

void check_joint(int joint, int first, int last, const char* what) {
  if (joint < first || joint > last) throw std::out_of_range(what);
}

}  // namespace

struct ArmWorld::Impl {
  OdeLibrary ode;
  ArmParams params;
  dWorldID world = nullptr;
  robot::PerArmJoint<dBodyID> body{};
  robot::PerArmJoint<dJointID> hinge{};
  robot::PerArmJoint<Eigen::Vector3d> com_local{};  // centre of mass in the body's DH frame
  dBodyID ball = nullptr;
  dJointID ball_fix = nullptr;

  robot::PerArmJoint<double> torque{};
  robot::PerArmJoint<double> prev_rate{};  // joint rates of the previous step, for the stop look-ahead
  robot::PerHandJoint<double> hand{}, hand_prev{}, hand_vel{};
  long steps = 0;

  BallState ball_state = BallState::held;
  double release_time = 0.0;
  Eigen::Vector3d release_pos = Eigen::Vector3d::Zero(), release_vel = Eigen::Vector3d::Zero();
  Eigen::Vector3d ball_pos = Eigen::Vector3d::Zero();
  std::optional<Eigen::Vector3d> landing;

  explicit Impl(const ArmParams& p) : params(p) {
    if (!(p.mass_scale > 0.0)) throw std::invalid_argument("ArmParams: mass_scale must be > 0");
    for (int k = 0; k < robot::kArmJoints; ++k) {
      if (!(p.viscous_friction[k] >= 0) || !(p.coulomb_friction[k] >= 0) || !(p.armature[k] >= 0))
        throw std::invalid_argument("ArmParams: friction and armature must be >= 0");
    }
    world = dWorldCreate();
    dWorldSetGravity(world, 0.0, -kGravity, 0.0);
    dWorldSetERP(world, kWorldErp);
    dWorldSetCFM(world, kWorldCfm);
    dWorldSetAutoDisableFlag(world, 0);

    // Build at q = 0: the hinge angles' zero is this pose, so ODE's angle equals the DH q.
    detail::Frames f;
    detail::dh_frames({}, f);
    for (std::size_t k = 0; k < robot::kArmJoints; ++k) {
      const Eigen::Isometry3d& frame = f[k + 3];
      const Eigen::Isometry3d& parent = f[k + 2];
      // The link is the segment from its joint (parent frame origin) to its own frame origin.
      const Eigen::Vector3d p0 = frame.inverse() * parent.translation();
      const double len = p0.norm();
      const double m = kLinkMass[k] * params.mass_scale;
      const double r = kLinkRadius[k];
      Eigen::Matrix3d inertia;
      if (len < kMinSegment) {
        com_local[k] = 0.5 * p0;
        inertia = Eigen::Matrix3d::Identity() * (0.4 * m * r * r);
      } else {
        com_local[k] = 0.5 * p0;
        const Eigen::Vector3d u = p0 / len;
        const double axial = 0.5 * m * r * r;
        const double perp = m * (3.0 * r * r + len * len) / 12.0;
        inertia = perp * (Eigen::Matrix3d::Identity() - u * u.transpose()) + axial * u * u.transpose();
      }
      // Armature: the rotor turns with the joint, so it adds inertia about the joint axis only.
      const Eigen::Vector3d axis = frame.linear().transpose() * parent.linear().col(2);
      inertia += params.armature[k] * axis * axis.transpose();
      body[k] = dBodyCreate(world);
      dMass mass;
      dMassSetZero(&mass);
      dMassSetParameters(&mass, m, 0, 0, 0, inertia(0, 0), inertia(1, 1), inertia(2, 2), inertia(0, 1),
                         inertia(0, 2), inertia(1, 2));
      dBodySetMass(body[k], &mass);
      set_pose(body[k], frame.linear(), frame * com_local[k]);
    }
    for (std::size_t k = 0; k < robot::kArmJoints; ++k) {
      const Eigen::Isometry3d& parent = f[k + 2];
      hinge[k] = dJointCreateHinge(world, nullptr);
      dJointAttach(hinge[k], body[k], k == 0 ? nullptr : body[k - 1]);  // torso (k = 0) is the static world
      const Eigen::Vector3d a = parent.translation();
      const Eigen::Vector3d z = parent.linear().col(2);
      dJointSetHingeAnchor(hinge[k], a.x(), a.y(), a.z());
      dJointSetHingeAxis(hinge[k], z.x(), z.y(), z.z());
      dJointSetHingeParam(hinge[k], dParamLoStop, kArmLowerDeg[k] * kDeg);
      dJointSetHingeParam(hinge[k], dParamHiStop, kArmUpperDeg[k] * kDeg);
      dJointSetHingeParam(hinge[k], dParamStopERP, kStopErp);
      dJointSetHingeParam(hinge[k], dParamStopCFM, kStopCfm);
      dJointSetHingeParam(hinge[k], dParamBounce, 0.0);
      // Coulomb friction as ODE's joint motor: target velocity 0 with at most the friction torque (implicit).
      dJointSetHingeParam(hinge[k], dParamVel, 0.0);
      dJointSetHingeParam(hinge[k], dParamFMax, params.coulomb_friction[k]);
    }
    ball = dBodyCreate(world);
    dMass bm;
    dMassSetSphereTotal(&bm, kBallMass, kBallRadius);
    dBodySetMass(ball, &bm);
  }

  ~Impl() {
    if (world != nullptr) dWorldDestroy(world);  // destroys bodies and joints
  }
  Impl(const Impl&) = delete;
  Impl& operator=(const Impl&) = delete;

  Eigen::Vector3d palm() const {
    // The palm is the origin of DH frame 9, the hand body's own frame.
    dVector3 out;
    const Eigen::Vector3d o = -com_local[6];
    dBodyGetRelPointPos(body[6], o.x(), o.y(), o.z(), out);
    return vec(out);
  }

  Eigen::Vector3d palm_velocity() const {
    dVector3 out;
    const Eigen::Vector3d o = -com_local[6];
    dBodyGetRelPointVel(body[6], o.x(), o.y(), o.z(), out);
    return vec(out);
  }

  // Full dynamic state of the bodies, for redoing a step (no allocation).
  struct BodyState {
    dQuaternion q;
    dVector3 p, v, w;
  };
  std::array<BodyState, 8> saved{};
  dBodyID any_body(std::size_t i) const { return i < 7 ? body[i] : ball; }
  void save_bodies() {
    for (std::size_t i = 0; i < saved.size(); ++i) {
      const dBodyID b = any_body(i);
      const dReal* q = dBodyGetQuaternion(b);
      const dReal* p = dBodyGetPosition(b);
      const dReal* v = dBodyGetLinearVel(b);
      const dReal* w = dBodyGetAngularVel(b);
      for (int c = 0; c < 4; ++c) saved[i].q[c] = q[c];
      for (int c = 0; c < 3; ++c) saved[i].p[c] = p[c], saved[i].v[c] = v[c], saved[i].w[c] = w[c];
    }
  }
  void restore_bodies() {
    for (std::size_t i = 0; i < saved.size(); ++i) {
      const dBodyID b = any_body(i);
      const BodyState& st = saved[i];
      dBodySetQuaternion(b, st.q);
      dBodySetPosition(b, st.p[0], st.p[1], st.p[2]);
      dBodySetLinearVel(b, st.v[0], st.v[1], st.v[2]);
      dBodySetAngularVel(b, st.w[0], st.w[1], st.w[2]);
    }
  }

  void grab_ball() {
    if (ball_fix != nullptr) {
      dJointDestroy(ball_fix);
      ball_fix = nullptr;
    }
    dBodyEnable(ball);
    const dReal* r = dBodyGetRotation(body[6]);
    Eigen::Matrix3d rot;
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) rot(i, j) = r[i * 4 + j];
    set_pose(ball, rot, palm());
    dBodySetLinearVel(ball, 0, 0, 0);
    ball_fix = dJointCreateFixed(world, nullptr);
    dJointAttach(ball_fix, ball, body[6]);
    dJointSetFixed(ball_fix);
    ball_state = BallState::held;
    landing.reset();
    ball_pos = palm();
  }

  robot::PerArmJoint<double> last_set_q{};  // the posture set_arm last put the arm in (clamped)

  void set_arm(const robot::PerArmJoint<double>& q_in) {
    robot::PerArmJoint<double> q{};
    for (int k = 0; k < robot::kArmJoints; ++k)
      q[k] = std::clamp(q_in[k], kArmLowerDeg[k] * kDeg, kArmUpperDeg[k] * kDeg);
    last_set_q = q;
    detail::Frames f;
    detail::dh_frames(q, f);
    for (std::size_t k = 0; k < robot::kArmJoints; ++k)
      set_pose(body[k], f[k + 3].linear(), f[k + 3] * com_local[k]);
    prev_rate = {};
    grab_ball();
  }

  void update_ball() {
    if (ball_state == BallState::held) {
      ball_pos = vec(dBodyGetPosition(ball));
      return;
    }
    if (ball_state != BallState::flying) return;
    const double t = static_cast<double>(steps) * kStep - release_time;
    const Eigen::Vector3d g(0.0, -kGravity, 0.0);
    const Eigen::Vector3d p = release_pos + release_vel * t + 0.5 * g * t * t;
    if (p.y() > 0.0) {
      ball_pos = p;
      return;
    }
    // First touch of Y = 0 (ball centre on the landing plane): the later root of y0 + vy T - g T^2 / 2 = 0.
    const double y0 = std::max(release_pos.y(), 0.0), vy = release_vel.y();
    const double tl = (vy + std::sqrt(vy * vy + 2.0 * kGravity * y0)) / kGravity;
    Eigen::Vector3d l = release_pos + release_vel * tl + 0.5 * g * tl * tl;
    l.y() = 0.0;
    landing = l;
    ball_pos = l;
    ball_state = BallState::landed;
  }
};

ArmWorld::ArmWorld(const ArmParams& params) : impl_(std::make_unique<Impl>(params)) {
  reset();
}
ArmWorld::~ArmWorld() = default;

void ArmWorld::reset() {
  Impl& s = *impl_;
  robot::PerArmJoint<double> q{};
  for (int k = 0; k < robot::kArmJoints; ++k)
    q[k] = s.params.start_deg[k] * kDeg + s.params.initial_offset_rad[k];
  s.torque = {};
  for (int h = 0; h < robot::kHandJoints; ++h) s.hand[h] = kHandClosedDeg[h] * kDeg;
  s.hand_prev = s.hand;
  s.hand_vel = {};
  s.steps = 0;
  s.prev_rate = {};
  s.release_time = 0.0;
  s.set_arm(q);
}

void ArmWorld::set_arm_state(const robot::PerArmJoint<double>& q) {
  impl_->set_arm(q);
}

ArmWorld::RestartPoint ArmWorld::restart_point() const {
  const Impl& s = *impl_;
  return {s.last_set_q, s.torque, s.hand, s.hand_prev, s.hand_vel, s.steps};
}

void ArmWorld::restart(const RestartPoint& point) {
  Impl& s = *impl_;
  s.torque = point.torque;
  s.hand = point.hand;
  s.hand_prev = point.hand_prev;
  s.hand_vel = point.hand_vel;
  s.steps = point.steps;
  s.release_time = 0.0;
  s.set_arm(point.q);  // the bodies exactly as then (the same poses from the same angles), the ball held
}

double ArmWorld::position(int joint) const {
  check_joint(joint, 0, kHandLast, "ArmWorld::position: joint out of range");
  if (joint < robot::kArmJoints) return dJointGetHingeAngle(impl_->hinge[joint]);
  return impl_->hand[joint - kHandFirst];
}

double ArmWorld::velocity(int joint) const {
  check_joint(joint, 0, kHandLast, "ArmWorld::velocity: joint out of range");
  if (joint < robot::kArmJoints) return dJointGetHingeAngleRate(impl_->hinge[joint]);
  return impl_->hand_vel[joint - kHandFirst];
}

void ArmWorld::set_torque(int joint, double nm) {
  check_joint(joint, 0, robot::kArmJoints - 1, "ArmWorld::set_torque: arm joints are 0..6");
  if (!std::isfinite(nm)) throw std::invalid_argument("ArmWorld::set_torque: torque must be finite");
  impl_->torque[joint] = nm;
}

double ArmWorld::torque(int joint) const {
  check_joint(joint, 0, robot::kArmJoints - 1, "ArmWorld::torque: arm joints are 0..6");
  return impl_->torque[joint];
}

void ArmWorld::set_hand_position(int joint, double rad) {
  check_joint(joint, kHandFirst, kHandLast, "ArmWorld::set_hand_position: hand joints are 7..15");
  if (!std::isfinite(rad)) throw std::invalid_argument("ArmWorld::set_hand_position: angle must be finite");
  impl_->hand[joint - kHandFirst] = std::clamp(rad, lower_limit(joint), upper_limit(joint));
}

void ArmWorld::release_ball() {
  Impl& s = *impl_;
  if (s.ball_state != BallState::held) return;
  s.release_pos = s.palm();
  s.release_vel = s.palm_velocity();
  s.release_time = time();
  dJointDestroy(s.ball_fix);
  s.ball_fix = nullptr;
  dBodyDisable(s.ball);  // from here on the flight is the exact parabola (update_ball), not integrated
  s.ball_state = BallState::flying;
  s.ball_pos = s.release_pos;
}

void ArmWorld::grip_ball() {
  impl_->grab_ball();
}

void ArmWorld::step() {
  Impl& s = *impl_;
  // Stops. ODE engages a stop only once the joint is past it, so a fast joint would sink in by about v * dt.
  // 1. Look-ahead: if this step would carry a joint past a stop (rate plain and extrapolated with the last
  //    step's acceleration; after an impact that "acceleration" is the impact), its joint motor lands it
  //    exactly on the stop instead (an inelastic impact). Otherwise the motor is the Coulomb friction.
  // 2. Impacts of one joint kick the others through the coupled inertia; a joint that still ends past a stop
  // it
  //    was inside of is added to the caught set and the step is redone from the saved state (rare, <= 3
  //    times).
  robot::PerArmJoint<double> q0{}, qd0{};
  robot::PerArmJoint<double> catch_rate{};
  robot::PerArmJoint<bool> catching{};
  for (int k = 0; k < robot::kArmJoints; ++k) {
    const dJointID j = s.hinge[k];
    q0[k] = dJointGetHingeAngle(j);
    qd0[k] = dJointGetHingeAngleRate(j);
    const double qd_ext = 2.0 * qd0[k] - s.prev_rate[k];
    const double q_hi = q0[k] + std::max(qd0[k], qd_ext) * kStep;
    const double q_lo = q0[k] + std::min(qd0[k], qd_ext) * kStep;
    const double lo = kArmLowerDeg[k] * kDeg, hi = kArmUpperDeg[k] * kDeg;
    if (q_hi > hi && q0[k] < hi) {
      catching[k] = true;
      catch_rate[k] = (hi - q0[k]) / kStep;
    } else if (q_lo < lo && q0[k] > lo) {
      catching[k] = true;
      catch_rate[k] = (lo - q0[k]) / kStep;
    }
  }
  s.prev_rate = qd0;
  s.save_bodies();
  for (int attempt = 0;; ++attempt) {
    for (int k = 0; k < robot::kArmJoints; ++k) {
      const dJointID j = s.hinge[k];
      dJointAddHingeTorque(j, s.torque[k] - s.params.viscous_friction[k] * qd0[k]);
      dJointSetHingeParam(j, dParamVel, catching[k] ? catch_rate[k] : 0.0);
      dJointSetHingeParam(j, dParamFMax, catching[k] ? kCatchTorque : s.params.coulomb_friction[k]);
    }
    dWorldStep(s.world, kStep);
    bool redo = false;
    for (int k = 0; k < robot::kArmJoints; ++k) {
      const double q = dJointGetHingeAngle(s.hinge[k]);
      const double lo = kArmLowerDeg[k] * kDeg, hi = kArmUpperDeg[k] * kDeg;
      if (!catching[k] && q > hi + kStopSlack && q0[k] <= hi) {
        catching[k] = true;
        catch_rate[k] = (hi - q0[k]) / kStep;
        redo = true;
      } else if (!catching[k] && q < lo - kStopSlack && q0[k] >= lo) {
        catching[k] = true;
        catch_rate[k] = (lo - q0[k]) / kStep;
        redo = true;
      }
    }
    if (!redo || attempt == kMaxRedo) break;
    s.restore_bodies();
  }
  for (int k = 0; k < robot::kArmJoints; ++k) {
    if (!catching[k]) continue;
    dJointSetHingeParam(s.hinge[k], dParamVel, 0.0);  // back to Coulomb friction
    dJointSetHingeParam(s.hinge[k], dParamFMax, s.params.coulomb_friction[k]);
  }
  ++s.steps;
  for (int h = 0; h < robot::kHandJoints; ++h) {
    s.hand_vel[h] = (s.hand[h] - s.hand_prev[h]) / kStep;
    s.hand_prev[h] = s.hand[h];
  }
  s.update_ball();
}

double ArmWorld::time() const {
  return static_cast<double>(impl_->steps) * kStep;
}
Eigen::Vector3d ArmWorld::palm() const {
  return impl_->palm();
}
Eigen::Vector3d ArmWorld::palm_velocity() const {
  return impl_->palm_velocity();
}
BallState ArmWorld::ball_state() const {
  return impl_->ball_state;
}
Eigen::Vector3d ArmWorld::ball_position() const {
  return impl_->ball_pos;
}

Eigen::Vector3d ArmWorld::ball_velocity() const {
  const Impl& s = *impl_;
  switch (s.ball_state) {
    case BallState::held:
      return vec(dBodyGetLinearVel(s.ball));
    case BallState::flying:
      return s.release_vel + Eigen::Vector3d(0.0, -kGravity, 0.0) * (time() - s.release_time);
    case BallState::landed:
      break;
  }
  return Eigen::Vector3d::Zero();
}

std::optional<Eigen::Vector3d> ArmWorld::landing_point() const {
  return impl_->landing;
}
const ArmParams& ArmWorld::params() const {
  return impl_->params;
}

double ArmWorld::lower_limit(int joint) {
  check_joint(joint, 0, kHandLast, "ArmWorld::lower_limit: joint out of range");
  return joint < robot::kArmJoints ? kArmLowerDeg[joint] * kDeg : kHandLowerDeg[joint - kHandFirst] * kDeg;
}

double ArmWorld::upper_limit(int joint) {
  check_joint(joint, 0, kHandLast, "ArmWorld::upper_limit: joint out of range");
  return joint < robot::kArmJoints ? kArmUpperDeg[joint] * kDeg : kHandUpperDeg[joint - kHandFirst] * kDeg;
}

robot::PerArmJoint<double> ArmWorld::setup_posture() {
  robot::PerArmJoint<double> q{};
  for (int k = 0; k < robot::kArmJoints; ++k) q[k] = robot::kSetupDeg[k] * kDeg;
  return q;
}

}  // namespace lancio::sim
