// Inverse-dynamics position control of the leader (arm b), eq 7 (tests/oracle_laws.py):
//
//     tau_b = Hbar_b* (qdd_db - K_db Edot - K_pb E + U_b) + nbar_b*             (eq 7)
//
// with E = q_b - q_db; one RNEA of the controller's nominal model of arm b with the object
// at the commanded acceleration. The nonlinear term enters with +nbar_b* and U_b with a
// plus sign (README "Conventions"), so the closed loop reads Edd + K_db Edot + K_pb E =
// U_b + ... as eq 8, 12 and 25 state.
#pragma once

#include "model.hpp"

namespace coopctrl
{
  struct LeaderLaw
  {
    ArmModel & arm;
    double K_db, K_pb;

    VecX command; // the commanded acceleration, kept to spare an allocation a period

    /// tau_b of eq 7 into ``tau``.
    void torque(
      const VecX & q, const VecX & v, const VecX & qdd_d, const VecX & E, const VecX & E_dot,
      const VecX & U, VecX & tau)
    {
      command = qdd_d - K_db * E_dot - K_pb * E + U;
      tau = arm.rnea(q, v, command);
    }
  };
} // namespace coopctrl
