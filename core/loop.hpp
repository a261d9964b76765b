// The closed loop (coopctrl/simulate.py, simulate): plant and controller of one run, which
// share nothing but the Measurement and the torques. Each period is logged as one row of
// the layout of ``columns()`` (simulate.LOGGED, besides t).
#pragma once

#include "controller.hpp"
#include "uncertainty.hpp"

#include <utility>

namespace coopctrl
{
  /// The vectors the loop logs each period, in row order: the log's one layout (Python
  /// reads the names as _loop.LOG_COLUMNS, simulate.LOGGED). Sizes: Loop::column_size.
  enum LogColumn
  {
    kQLeader,
    kVLeader,
    kQFollower,
    kVFollower,
    kWrench,
    kWrenchRate,
    kTrueParameters, // written by the caller (Python knows the plant's truth)
    kTauLeader,
    kTauFollower,
    kQDesired,
    kWrenchDesired,
    kX,
    kY,
    kU,
    kEstimate, // written by Controller::step (Phat before the period's update)
    kLogColumns
  };
  extern const char * const kLogColumnNames[kLogColumns];

  class Loop
  {
  public:
    Loop(
      ArmModel & both, int tool, int contact, ArmModel & leader, int leader_tool,
      ArmModel & follower, int follower_tool, const TaskSpace & task, const SE3 & tool_in_object);

    Plant plant;
    Controller controller;
    /// What the cell puts between plant and controller (off unless ``uncertainty.active``).
    Uncertainty uncertainty;
    /// A foreign plant that replaces ``plant`` in run(), or null.
    PlantDriver * driver = nullptr;

    /// The logged vectors and their sizes, in row order (LogColumn).
    std::vector<std::pair<std::string, int>> columns() const;
    int column_size(LogColumn column) const;
    /// Where a column starts in a row.
    int column_offset(LogColumn column) const;
    int width() const;
    /// Inputs on the grid: per period the object's path (rows x 3 dim) and F_da (rows x 3
    /// dim); per substep the disturbance at its start (rows S + 1 rows of n) and middle
    /// (rows S), or null for none. The arrays must outlive the runs.
    void set_inputs(
      long long rows, const double * path, const double * force, const double * at,
      const double * mid);
    /// Periods first .. last - 1; row k of ``log`` (``width()`` columns) gets period k's
    /// signals, the true parameters left to the caller. ``clock`` (2 per period, ns of
    /// measure + controller and of the plant step) may be null. Returns the periods logged
    /// and how the run stopped.
    std::pair<long long, Stop> run(long long first, long long last, double * log, double * clock);
    /// ns of each of ``iterations`` runs of the Pinocchio calls ``counts`` (per model:
    /// leader, follower, both; per Call kind), made on the loop's models at the plant's
    /// state and nothing else: the loop's floor.
    std::vector<double> floor_calls(
      const std::vector<std::array<long long, kCallKinds>> & counts, int iterations);

  private:
    long long rows_ = 0;
    /// Where column ``c``'s values (column_size of them) are this period, or null for the
    /// ones written elsewhere; the torques as held (tau_, after the torque limits).
    const double * logged(int c, const Measurement & m, const Output & out) const;
    VecX tau_;             // [tau_b, tau_a] of the period
    Measurement measured_; // the period's measurement
  };
} // namespace coopctrl
