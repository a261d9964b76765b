// The core's calls back into Python (coopctrl/compiled.py sets them up): the hooks of a
// Python subclass's overridden steps (hooks.hpp) and a foreign plant that implements only
// PlantInterface (time, measure, step; plant.hpp PlantDriver). Each call takes the GIL,
// which the loop releases while it runs.
#pragma once

#include "hooks.hpp"
#include "plant.hpp"

#include <pybind11/pybind11.h>

#include <memory>

namespace coopctrl
{
  /// Sizes a callback's arrays must have.
  struct Sizes
  {
    int nb, na, dim;
    long parameters;
    /// The Python exception types that stop a run as diverged inside the controller.
    const pybind11::object * stopping = nullptr;
  };

  /// ``hooks`` from a dict of Python callables by hook name (adaptive_update, robust_term,
  /// leader_torque, follower_torque, control); a name not given leaves the compiled law.
  /// ``sizes.stopping`` must outlive the hooks.
  void install_hooks(Hooks & hooks, const pybind11::dict & callables, const Sizes & sizes);

  /// ``extended``'s projection hook (extended.hpp): ``f(target, previous)``, the nearest
  /// consistent estimate, from Python (the rare period in which the test fails).
  std::function<VecX(const VecX & target, const VecX & previous)> projection_hook(
    const pybind11::function & f, const Sizes & sizes);

  /// A PlantDriver that calls ``plant.measure()`` and ``plant.step(tau_b, tau_a, duration)``;
  /// an exception of type ``divergence`` from step is the plant's divergence.
  std::unique_ptr<PlantDriver> foreign_plant(
    const pybind11::object & plant, const pybind11::object & divergence, const Sizes & sizes);
} // namespace coopctrl
