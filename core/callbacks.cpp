#include "callbacks.hpp"

#include <pybind11/numpy.h>

#include <cmath>

namespace py = pybind11;

namespace coopctrl
{
  namespace
  {
    typedef py::array_t<double, py::array::c_style | py::array::forcecast> Array;

    py::array_t<double> to_python(const VecX & x)
    {
      py::array_t<double> out(x.size());
      std::copy(x.data(), x.data() + x.size(), out.mutable_data());
      return out;
    }

    py::array_t<double> to_python(const MatX & M)
    {
      py::array_t<double> out(std::vector<py::ssize_t>{M.rows(), M.cols()});
      Eigen::Map<Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(
        out.mutable_data(), M.rows(), M.cols()) = M;
      return out;
    }

    /// ``value`` as a vector of ``size`` numbers, or Stop{kState} naming ``what``.
    VecX from_python(const py::handle & value, long size, const char * what)
    {
      Array array;
      try
      {
        array = Array::ensure(value);
      }
      catch (const py::error_already_set &)
      {
        array = Array();
      }
      if (!array || array.size() != size)
        throw Stop{
          kState, format(
                    "%s gave %s; expected %ld numbers", what,
                    py::repr(value).cast<std::string>().substr(0, 200).c_str(), size)};
      return Eigen::Map<const VecX>(array.data(), size);
    }

    /// The Output of ``f(t, q_b, qd_b, q_a, qd_a, F_a, Fdot_a)``, which returns (tau_b,
    /// tau_a, q_db, F_da, X, Y, U, Phat); Phat goes to ``logged``. The errors that
    /// stop the run as diverged in the controller (DivergenceError, SingularityError:
    /// the names in ``s.stopping``) become Stop{kSingularity}.
    Output called_controller(
      const py::function & f, const Measurement & m, double * logged, const Sizes & s)
    {
      py::object result;
      try
      {
        result = f(
          m.t, to_python(m.q_leader), to_python(m.v_leader), to_python(m.q_follower),
          to_python(m.v_follower), to_python(m.wrench), to_python(m.wrench_rate));
      }
      catch (py::error_already_set & error)
      {
        if (!s.stopping || !error.matches(*s.stopping))
          throw;
        throw Stop{kSingularity, py::str(error.value()).cast<std::string>()};
      }
      const py::tuple parts = result.cast<py::tuple>();
      if (parts.size() != 8)
        throw Stop{kState, "the controller's step gave no ControlOutput"};
      const int e = s.nb + s.dim;
      Output out;
      out.tau_leader = from_python(parts[0], s.nb, "the controller's tau_leader");
      out.tau_follower = from_python(parts[1], s.na, "the controller's tau_follower");
      out.q_desired = from_python(parts[2], s.nb, "the controller's q_desired");
      out.wrench_desired = from_python(parts[3], s.dim, "the controller's wrench_desired");
      out.X = from_python(parts[4], e, "the controller's X");
      out.Y = from_python(parts[5], e, "the controller's Y");
      out.U = from_python(parts[6], e, "the controller's U");
      const VecX estimate = from_python(parts[7], s.parameters, "the controller's estimate");
      std::copy(estimate.data(), estimate.data() + estimate.size(), logged);
      return out;
    }

    class ForeignPlant : public PlantDriver
    {
    public:
      ForeignPlant(const py::object & plant, const py::object & divergence, const Sizes & sizes)
      : plant_(plant), divergence_(divergence), sizes_(sizes)
      {
      }

      ~ForeignPlant() override
      {
        py::gil_scoped_acquire gil;
        plant_ = py::object();
        divergence_ = py::object();
      }

      Measurement measure() override
      {
        py::gil_scoped_acquire gil;
        const py::object m = plant_.attr("measure")();
        Measurement out;
        out.t = m.attr("t").cast<double>();
        if (!std::isfinite(out.t))
          throw Stop{kState, format("the plant's measure().t is not finite (%g)", out.t)};
        const char * names[6] = {"q_leader",   "v_leader", "q_follower",
                                 "v_follower", "wrench",   "wrench_rate"};
        VecX * fields[6] = {&out.q_leader,   &out.v_leader, &out.q_follower,
                            &out.v_follower, &out.wrench,   &out.wrench_rate};
        const long sizes[6] = {sizes_.nb, sizes_.nb, sizes_.na, sizes_.na, sizes_.dim, sizes_.dim};
        for (int i = 0; i < 6; ++i)
        {
          *fields[i] = from_python(
            m.attr(names[i]), sizes[i], format("the plant's measure().%s", names[i]).c_str());
          // A plant whose state left the finite numbers has diverged, as coopctrl's own
          // plant says of itself (Plant::checked): the run ends there, logged up to it.
          // Its first measurement, though, is the plant's start, not a divergence.
          if (!fields[i]->allFinite())
            throw Stop{
              measured_ ? kDivergence : kState,
              format(
                "t = %.4f s: the plant's %smeasure().%s is not finite (%s)%s", out.t,
                measured_ ? "" : "first ", names[i],
                vector_text(fields[i]->data(), (int)fields[i]->size()).c_str(),
                measured_ ? "; the plant diverged" : "")};
        }
        measured_ = true;
        return out;
      }

      void step(const VecX & tau, double duration) override
      {
        py::gil_scoped_acquire gil;
        try
        {
          plant_.attr("step")(
            to_python(VecX(tau.head(sizes_.nb))), to_python(VecX(tau.tail(sizes_.na))), duration);
        }
        catch (py::error_already_set & error)
        {
          if (!error.matches(divergence_))
            throw;
          throw Stop{kDivergence, py::str(error.value()).cast<std::string>()};
        }
      }

    private:
      py::object plant_, divergence_;
      Sizes sizes_;
      bool measured_ = false; // a finite measurement was taken
    };
  } // namespace

  void install_hooks(Hooks & hooks, const py::dict & callables, const Sizes & s)
  {
    hooks = Hooks();
    for (const auto item : callables)
    {
      const std::string name = item.first.cast<std::string>();
      const py::function f = item.second.cast<py::function>();
      if (name == "adaptive_update")
        hooks.adaptive_update = [f, s](const VecX & estimate, const VecX & projected, double dt) {
          py::gil_scoped_acquire gil;
          return from_python(
            f(to_python(estimate), to_python(projected), dt), s.parameters,
            "the adaptive law's advance");
        };
      else if (name == "robust_term")
        hooks.robust_term = [f, s](int arm, const VecX & mu, const VecX & X, const VecX & Y) {
          py::gil_scoped_acquire gil;
          return from_python(
            f(arm, to_python(mu), to_python(X), to_python(Y)), arm ? s.dim : s.nb,
            "the controller's robust_term");
        };
      else if (name == "leader_torque")
        hooks.leader_torque = [f, s](
                                const VecX & q, const VecX & v, const VecX & qdd_d, const VecX & E,
                                const VecX & E_dot, const VecX & U) {
          py::gil_scoped_acquire gil;
          return from_python(
            f(to_python(q), to_python(v), to_python(qdd_d), to_python(E), to_python(E_dot),
              to_python(U)),
            s.nb, "the leader's torque");
        };
      else if (name == "follower_torque")
        hooks.follower_torque =
          [f, s](
            const VecX & q, const VecX & v, const VecX & F, const VecX & F_dot, const VecX & Fdd_d,
            const VecX & E_f, const VecX & E_f_dot, const VecX & U, const MatX & J,
            const MatX & J_inv, const MatX & J_dot) {
            py::gil_scoped_acquire gil;
            return from_python(
              f(to_python(q), to_python(v), to_python(F), to_python(F_dot), to_python(Fdd_d),
                to_python(E_f), to_python(E_f_dot), to_python(U), to_python(J), to_python(J_inv),
                to_python(J_dot)),
              s.na, "the follower's torque");
          };
      else if (name == "control")
        hooks.control = [f, s](const Measurement & m, double * logged) {
          py::gil_scoped_acquire gil;
          return called_controller(f, m, logged, s);
        };
      else
        throw std::invalid_argument("unknown hook '" + name + "'");
    }
  }

  std::function<VecX(const VecX & target, const VecX & previous)> projection_hook(
    const py::function & f, const Sizes & s)
  {
    return [f, s](const VecX & target, const VecX & previous) {
      py::gil_scoped_acquire gil;
      return from_python(
        f(to_python(target), to_python(previous)), s.parameters, "the consistency projection");
    };
  }

  std::unique_ptr<PlantDriver> foreign_plant(
    const py::object & plant, const py::object & divergence, const Sizes & sizes)
  {
    return std::unique_ptr<PlantDriver>(new ForeignPlant(plant, divergence, sizes));
  }
} // namespace coopctrl
