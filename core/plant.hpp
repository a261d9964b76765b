// The plant (coopctrl/plant.py, SimulatedPlant): both arms as one Pinocchio model,
// integrated with fixed-step RK4 under held torques, the disturbance and the sensor spring.
//
//     H_b* qdd_b + n_b* = tau_b + D_b + J_c^T F_a                           (eq 6)
//     H_a qdd_a + C_a   = tau_a + D_a - J_a^T F_a                           (eq 1)
//     F_a = K_pp e(x_a, x_c)                                                (eq 16)
//
// F_a is the wrench the follower's tool applies to the object (README "Conventions").
#pragma once

#include "task_space.hpp"

namespace coopctrl
{
  /// What the plant knows of the sensor at one state.
  struct Sensor
  {
    VecX wrench;        // F_a = K_pp e
    MatX relative;      // J_a - J_c, task rows, columns [q_b, q_a]
    SE3 tool, contact;  // placements (the spatial rate needs them)
  };

  struct Measurement
  {
    double t;
    VecX q_leader, v_leader, q_follower, v_follower, wrench, wrench_rate;
  };

  /// A plant the loop drives through measure and step alone (PlantInterface): a foreign
  /// plant, in Python through the bindings, in place of Plant.
  struct PlantDriver
  {
    virtual ~PlantDriver() = default;
    virtual Measurement measure() = 0;
    /// Hold [tau_b, tau_a] for ``duration``; Stop{kDivergence} if the plant diverged.
    virtual void step(const VecX & tau, double duration) = 0;
  };

  class Plant
  {
  public:
    /// ``both``: leader joints first; ``tool``, ``contact``: its frame indices.
    Plant(ArmModel & both, int leader_nv, int tool, int contact, const TaskSpace & task);

    ArmModel & both;
    TaskSpace task;
    int nb, na;
    VecX stiffness;
    int substeps = 1;
    double max_speed = 100.0, max_deflection = 1.0;
    VecX state; // [q_b, q_a, v_b, v_a]
    double time = 0.0;
    // Disturbances [D_b, D_a] at t and t + h/2 of each substep (and the last end), or none.
    const double * disturbance_at = nullptr;
    const double * disturbance_mid = nullptr;
    long long substep_index = 0;

    /// Take a new state (and time) and its sensor kinematics.
    void set_state(const VecX & x, double t);
    Measurement measure() const;
    /// measure() into ``m``, reusing its vectors.
    void measure(Measurement & m) const;
    /// Hold [tau_b, tau_a] for ``duration``: ``substeps`` RK4 steps, then the divergence
    /// checks (Stop{kDivergence}).
    void step(const VecX & tau, double duration);
    /// F_a and J_a - J_c at joint positions q (one Jacobian pass): the measured state's.
    void kinematics(const VecRef & q, Sensor & out);
    /// F_a and the placements alone (forward kinematics, no Jacobian): an RK4 stage's.
    void stage_kinematics(const VecRef & q, Sensor & out);
    /// dF_a/dt at state x with its sensor kinematics s.
    VecX rate(const Sensor & s, const VecX & x) const;
    /// rate() into ``out``, on buffers kept between calls (the measurement's, each period).
    void rate(const Sensor & s, const VecX & x, VecX & out) const;
    /// ``out`` = d(state)/dt = [v; qdd] at state x under the joint torques ``torque``
    /// (held torques plus disturbance; eq 1, 6 and 16), as an RK4 stage computes it.
    void derivative(const VecX & x, const VecX & torque, Eigen::Ref<VecX> out);
    int tool_frame() const
    {
      return tool_;
    }

  private:
    int n;
    int tool_, contact_;
    Sensor sensed_, stage_;
    Mat6X full_, full_contact_;
    MatX stages_; // RK4 stage derivatives [v; qdd], a column each
    VecX x_, y_, held0_, held_mid_, held1_, deflection_; // step's buffers, sized once
    mutable VecX contact_twist_, relative_; // rate()'s
    FrameWrench wrenches_[2];               // -F_a on the tool, F_a on the contact
    /// ``out`` = qdd of both arms at (q, v) under ``torque`` and the sensor's
    /// -(J_a - J_c)^T F_a: F_a applied as the external wrench -F_a on the tool and F_a on
    /// the contact (eq 1, 6).
    void accelerate(
      const VecRef & q, const VecRef & v, const VecX & torque, const Sensor & s,
      Eigen::Ref<VecX> out);
    void checked(const VecX & x, double t);
    /// The placements and F_a from the joint placements of the last kinematics pass.
    void sense(Sensor & out);
  };
} // namespace coopctrl
