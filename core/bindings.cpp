// Python bindings of the core (module coopctrl._loop; coopctrl/compiled.py drives it).
#include "callbacks.hpp"
#include "loop.hpp"
#include "monitor.hpp"

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

namespace py = pybind11;

namespace coopctrl
{
  namespace
  {
    typedef py::array_t<double, py::array::c_style | py::array::forcecast> Array;

    const double * data_of(const Array & array, py::ssize_t size, const char * what)
    {
      if (array.size() != size)
        throw std::invalid_argument(
          format("%s: expected %zd numbers, got %zd", what, size, array.size()));
      return array.data();
    }

    SE3 se3(const double * h)
    {
      Mat3 R;
      R << h[0], h[1], h[2], h[4], h[5], h[6], h[8], h[9], h[10];
      return SE3(R, Vec3(h[3], h[7], h[11]));
    }

    Array array_of(const VecX & x)
    {
      Array out(x.size());
      std::copy(x.data(), x.data() + x.size(), out.mutable_data());
      return out;
    }

    Array matrix_of(const MatX & M)
    {
      Array out(std::vector<py::ssize_t>{M.rows(), M.cols()});
      Eigen::Map<Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(
        out.mutable_data(), M.rows(), M.cols()) = M;
      return out;
    }

    VecX vector_of(const Array & a)
    {
      return Eigen::Map<const VecX>(a.data(), a.size());
    }

    MatX rows_of(const Array & a, int columns, const char * what)
    {
      if (a.ndim() != 2 || a.shape(1) != columns)
        throw std::invalid_argument(format("%s: expected rows of %d numbers", what, columns));
      return Eigen::Map<const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(
        a.data(), a.shape(0), columns);
    }

    /// "an array of shape (2, 3)" for the error messages.
    std::string shape_text(const Array & a)
    {
      std::string out = "an array of shape (";
      for (py::ssize_t d = 0; d < a.ndim(); ++d)
        out += (d ? ", " : "") + std::to_string(a.shape(d));
      return out + (a.ndim() == 1 ? ",)" : ")");
    }

    /// ``a`` as a vector of ``n`` numbers, else std::invalid_argument naming ``what``.
    VecX sized(const Array & a, long n, const char * what)
    {
      if (a.ndim() != 1 || a.size() != n)
        throw std::invalid_argument(
          format("%s: expected a vector of %ld numbers, got %s", what, n, shape_text(a).c_str()));
      return vector_of(a);
    }

    /// ``a`` as a vector of any length (at least one number), else std::invalid_argument.
    VecX vector_arg(const Array & a, const char * what)
    {
      if (a.ndim() != 1 || a.size() < 1)
        throw std::invalid_argument(
          format("%s: expected a vector of numbers, got %s", what, shape_text(a).c_str()));
      return vector_of(a);
    }

    /// ``a`` as a ``rows`` x ``columns`` matrix, else std::invalid_argument naming ``what``.
    MatX shaped(const Array & a, long rows, long columns, const char * what)
    {
      if (a.ndim() != 2 || a.shape(0) != rows || a.shape(1) != columns)
        throw std::invalid_argument(format(
          "%s: expected a %ld x %ld matrix, got %s", what, rows, columns, shape_text(a).c_str()));
      return rows_of(a, (int)columns, what);
    }

    std::unique_ptr<ArmModel> make_arm(
      const std::vector<std::string> & types, const std::vector<int> & parents,
      const Array & axes, const Array & placements, const Array & inertias,
      const Array & armature, const Array & gravity,
      const std::vector<std::pair<int, Array>> & frames)
    {
      const py::ssize_t n = (py::ssize_t)types.size();
      if ((py::ssize_t)parents.size() != n)
        throw std::invalid_argument("one parent per joint");
      const double * axis = data_of(axes, 3 * n, "axes");
      const double * placement = data_of(placements, 16 * n, "placements");
      std::vector<JointDescription> joints;
      for (py::ssize_t j = 0; j < n; ++j)
        joints.push_back(JointDescription{
          types[j], parents[j], Vec3(axis[3 * j], axis[3 * j + 1], axis[3 * j + 2]),
          se3(placement + 16 * j)});
      std::vector<std::pair<int, SE3>> described;
      for (const auto & frame : frames)
        described.emplace_back(frame.first, se3(data_of(frame.second, 16, "frame placement")));
      const double * g = data_of(gravity, 3, "gravity");
      auto arm = std::unique_ptr<ArmModel>(new ArmModel(
        joints, data_of(inertias, 10 * n, "inertias"), armature.data(), Vec3(g[0], g[1], g[2]),
        described));
      data_of(armature, arm->nv(), "armature");
      return arm;
    }

    std::vector<Block> blocks_of(const py::list & items)
    {
      std::vector<Block> out;
      for (const py::handle item : items)
      {
        const py::tuple entry = item.cast<py::tuple>();
        Block block;
        block.joint = entry[0].cast<int>();
        const Array AB = entry[1].cast<Array>();
        if (AB.ndim() != 2 || AB.shape(0) != 10)
          throw std::invalid_argument("A B must be 10 x k");
        block.AB = Eigen::Map<const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(
          AB.data(), 10, AB.shape(1));
        block.columns = entry[2].cast<std::vector<int>>();
        out.push_back(block);
      }
      return out;
    }

    RobustGains robust_of(const py::dict & settings, const char * key)
    {
      const std::vector<double> g = settings[key].cast<std::vector<double>>();
      if (g.size() != 4)
        throw std::invalid_argument(format("%s: expected eps, b1, b2, b3", key));
      return RobustGains{g[0], g[1], g[2], g[3]};
    }

    MatX matrix_from(const py::handle & value, const char * what)
    {
      const Array a = value.cast<Array>();
      if (a.ndim() != 2)
        throw std::invalid_argument(format("%s: expected a matrix", what));
      return rows_of(a, (int)a.shape(1), what);
    }

    /// A prediction continued from the Python one's state (its filter and last sample).
    void resume_prediction(MomentumPrediction & p, const py::dict & d)
    {
      const MatX Phi = matrix_from(d["Phi"], "Phi");
      if (Phi.rows() != p.Phi.rows() || Phi.cols() != p.Phi.cols())
        throw std::invalid_argument("Phi: one row per joint, one column per parameter");
      p.Phi = Phi;
      p.offset = vector_of(d["offset"].cast<Array>());
      if (d["previous"].is_none())
        return;
      const py::tuple v = d["previous"].cast<py::tuple>();
      MomentumSample & s = p.previous;
      s.p = vector_of(v[0].cast<Array>());
      s.beta = vector_of(v[1].cast<Array>());
      s.Y_p = matrix_from(v[2], "Y_p");
      s.Y_b = matrix_from(v[3], "Y_b");
      s.f = vector_of(v[4].cast<Array>());
      p.has_previous = true;
    }

    /// One body of the consistent set: indices, and (a, b) if linear, else its LMIs.
    ConsistentBody consistent_body(const py::dict & d)
    {
      ConsistentBody body;
      body.indices = d["indices"].cast<std::vector<int>>();
      const int k = (int)body.indices.size();
      body.linear = !d["linear"].is_none();
      if (body.linear)
      {
        const py::tuple ab = d["linear"].cast<py::tuple>();
        body.a = rows_of(ab[0].cast<Array>(), k, "a");
        body.b = vector_of(ab[1].cast<Array>());
        return body;
      }
      for (const py::handle item : d["blocks"].cast<py::list>())
      {
        const py::tuple block = item.cast<py::tuple>();
        const MatX A0 = matrix_from(block[0], "A0");
        const Array A = block[1].cast<Array>();
        const py::ssize_t n = A0.rows();
        if (A.ndim() != 3 || A.shape(0) != k || A.shape(1) != n || A.shape(2) != n)
          throw std::invalid_argument("A: one square matrix per adapted parameter");
        std::vector<MatX> slices;
        for (int i = 0; i < k; ++i)
          slices.push_back(
            Eigen::Map<const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(
              A.data() + i * n * n, n, n));
        body.A0.push_back(A0);
        body.A.push_back(slices);
      }
      return body;
    }

    /// Everything a run's loop keeps besides the models, from the dict that
    /// coopctrl.compiled._settings makes.
    void configure(Loop & loop, const py::dict & s)
    {
      auto number = [&](const char * key) { return s[key].cast<double>(); };
      auto vector = [&](const char * key) { return vector_of(s[key].cast<Array>()); };
      Plant & plant = loop.plant;
      plant.stiffness = vector("sensor_stiffness");
      if (plant.stiffness.size() != plant.task.dim())
        throw std::invalid_argument("sensor_stiffness: one entry per task coordinate");
      plant.substeps = s["substeps"].cast<int>();
      plant.max_speed = number("max_speed");
      plant.max_deflection = number("max_deflection");
      Controller & c = loop.controller;
      c.follower.stiffness = vector("stiffness");
      c.follower.compliance = c.follower.stiffness.cwiseInverse();
      c.leader.K_db = number("K_db");
      c.leader.K_pb = number("K_pb");
      c.follower.K_df = number("K_df");
      c.follower.K_pf = number("K_pf");
      c.follower.posture_K_p = number("posture_K_p");
      c.follower.posture_K_d = number("posture_K_d");
      c.follower.rest = vector("posture_rest");
      if (c.follower.redundant && c.follower.rest.size() != c.follower.arm.nv())
        throw std::invalid_argument("posture_rest: one entry per follower joint");
      c.reference.free = s["free"].cast<std::vector<int>>();
      c.adaptive = s["adaptive"].cast<bool>();
      c.robust = s["robust"].cast<bool>();
      if (c.robust)
      {
        c.robust_leader = robust_of(s, "robust_leader");
        c.robust_follower = robust_of(s, "robust_follower");
      }
      c.period = number("period");
      AdaptiveLaw & law = c.law;
      law.nominal = vector("nominal");
      law.rates = vector("rates");
      law.estimate = vector("estimate");
      c.adapting = s["law"].cast<bool>();
      law.blocks_leader = blocks_of(s["blocks_leader"].cast<py::list>());
      law.blocks_follower = blocks_of(s["blocks_follower"].cast<py::list>());
      law.leader_columns = s["leader_columns"].cast<std::vector<int>>();
      law.follower_columns = s["follower_columns"].cast<std::vector<int>>();
      const long p = law.nominal.size();
      if (c.adapting && (law.rates.size() != p || law.estimate.size() != p))
        throw std::invalid_argument("rates and estimate need one entry per parameter");
      if (!c.adapting)
        law.estimate = law.nominal;
    }

    /// Continue ``r`` from ``q`` as the solution there (LeaderReference::resume) with the
    /// latest rows of the Stormer start: ``history`` is (t, q, qd, qdd) per row, oldest
    /// first (LeaderReference::recent).
    void restore_reference(LeaderReference & r, const Array & q, const Array & history)
    {
      const int nq = r.arm.nq(), nv = r.arm.nv();
      const VecX start = sized(q, nq, "q_guess");
      const int row = 1 + nq + 2 * nv;
      if (history.size() % row != 0 || history.size() / row > 4)
        throw std::invalid_argument(format(
          "history: expected at most 4 rows of %d numbers (t, q, qd, qdd), got %s", row,
          shape_text(history).c_str()));
      r.resume(start);
      const double * h = history.data();
      for (py::ssize_t i = 0; i < history.size() / row; ++i, h += row)
        r.recent.push_back(Recent{
          h[0], Eigen::Map<const VecX>(h + 1, nq), Eigen::Map<const VecX>(h + 1 + nq, nv),
          Eigen::Map<const VecX>(h + 1 + nq + nv, nv)});
    }

    /// (q_guess, known, history) of ``r``: what restore_reference takes back (``known``:
    /// q_guess is the last solution).
    py::tuple reference_state_of(const LeaderReference & r)
    {
      const int nq = r.arm.nq(), nv = r.arm.nv();
      const int row = 1 + nq + 2 * nv;
      Array history(std::vector<py::ssize_t>{(py::ssize_t)r.recent.size(), row});
      double * h = history.mutable_data();
      for (const Recent & entry : r.recent)
      {
        *h++ = entry.t;
        for (const VecX * v : {&entry.q, &entry.qd, &entry.qdd})
          for (int i = 0; i < v->size(); ++i)
            *h++ = (*v)[i];
      }
      return py::make_tuple(array_of(r.q_guess), r.known, history);
    }

    struct PyLoop
    {
      Loop loop;
      Array path, force, at, mid, noise;
      std::unique_ptr<PlantDriver> foreign;
      py::object stopping = py::none();

      PyLoop(
        ArmModel & both, int tool, int contact, ArmModel & leader, int leader_tool,
        ArmModel & follower, int follower_tool, bool spatial, const Array & tool_in_object,
        const py::dict & settings)
      : loop(
          both, tool, contact, leader, leader_tool, follower, follower_tool, TaskSpace{spatial},
          se3(data_of(tool_in_object, 16, "tool_in_object")))
      {
        configure(loop, settings);
      }

      void set_inputs(const Array & path_, const Array & force_, const Array & at_, const Array & mid_)
      {
        const int d = loop.plant.task.dim();
        const long long rows = path_.size() / (3 * d);
        if (path_.size() != 3 * d * rows || force_.size() != 3 * d * rows)
          throw std::invalid_argument("path and force need 3 dim numbers per period");
        const int n = loop.plant.nb + loop.plant.na;
        const long long substeps = rows * loop.plant.substeps;
        if (at_.size() != 0 && (at_.size() != n * (substeps + 1) || mid_.size() != n * substeps))
          throw std::invalid_argument("disturbance rows do not match the grid");
        path = path_;
        force = force_;
        at = at_;
        mid = mid_;
        loop.set_inputs(
          rows, path.data(), force.data(), at.size() ? at.data() : nullptr,
          at.size() ? mid.data() : nullptr);
      }

      py::tuple run(long long first, long long last, py::array_t<double> log, py::object timing)
      {
        double * clock = nullptr;
        if (!timing.is_none())
        {
          py::array_t<double> times = timing.cast<py::array_t<double>>();
          if (times.ndim() != 2 || times.shape(1) != 2 || times.shape(0) < last
              || !(times.flags() & py::array::c_style) || !times.writeable())
            throw std::invalid_argument("timing must be a writable C-contiguous N x 2 array");
          clock = times.mutable_data();
        }
        const int w = loop.width();
        if (noise.size() && noise.size() / loop.plant.task.dim() < last)
          throw std::invalid_argument("noise: fewer rows than periods");
        if (log.ndim() != 2 || log.shape(1) != w || log.shape(0) < last)
          throw std::invalid_argument(format("log must have %d columns", w));
        if (!(log.flags() & py::array::c_style) || !log.writeable())
          throw std::invalid_argument("log must be a writable C-contiguous array");
        std::pair<long long, Stop> result;
        {
          py::gil_scoped_release release;
          result = loop.run(first, last, log.mutable_data(), clock);
        }
        return py::make_tuple(result.first, (int)result.second.kind, result.second.message);
      }

      Sizes sizes() const
      {
        return Sizes{
          loop.plant.nb, loop.plant.na, loop.plant.task.dim(),
          (long)loop.controller.law.nominal.size()};
      }

      /// The controller's Python hooks; ``stopping`` (a tuple of exception types) are the
      /// errors of a Python controller that stop the run as diverged.
      void set_hooks(const py::dict & callables, const py::object & stopping_)
      {
        stopping = stopping_;
        Sizes s = sizes();
        s.stopping = &stopping;
        install_hooks(loop.controller.hooks, callables, s);
      }

      /// Drive ``plant`` (PlantInterface) in place of the compiled plant, or the compiled
      /// plant again for None.
      void set_plant(const py::object & plant, const py::object & divergence)
      {
        loop.driver = nullptr;
        foreign.reset();
        if (plant.is_none())
          return;
        foreign = foreign_plant(plant, divergence, sizes());
        loop.driver = foreign.get();
      }

      /// The uncertainty of uncertainty.hpp from coopctrl.uncertainty's settings.
      void set_uncertainty(const py::dict & s)
      {
        Uncertainty & u = loop.uncertainty;
        const int d = loop.plant.task.dim(), n = loop.plant.nb + loop.plant.na;
        u = Uncertainty();
        u.active = s["active"].cast<bool>();
        u.bias = vector_of(s["bias"].cast<Array>());
        noise = s["noise"].cast<Array>();
        u.noise = noise.size() ? noise.data() : nullptr;
        u.resolution = s["resolution"].cast<double>();
        u.delay = s["delay"].cast<int>();
        u.torque_limit = vector_of(s["torque_limit"].cast<Array>());
        if (u.bias.size() && u.bias.size() != d)
          throw std::invalid_argument(format("bias: expected %d numbers", d));
        if (u.torque_limit.size() && u.torque_limit.size() != n)
          throw std::invalid_argument(format("torque_limit: expected %d numbers", n));
        if (noise.size() && noise.size() % d)
          throw std::invalid_argument(format("noise: expected rows of %d numbers", d));
      }

      /// Make the controller ``extended`` (core/extended.hpp) from coopctrl.compiled's
      /// settings: gains, the leader's contact frame, the predictions (role, Pbar and the
      /// state they continue from), the consistent set's bodies and the projection.
      void set_extended(const py::dict & s, const py::list & bodies, const py::object & project)
      {
        Controller & c = loop.controller;
        auto x = std::unique_ptr<Extended>(new Extended);
        ExtendedGains & g = x->gains;
        g.coupling = s["coupling"].cast<double>();
        g.contact = s["contact"].cast<double>();
        g.composite = s["composite"].cast<double>();
        g.coefficient = s["coefficient"].cast<double>();
        g.regularization = s["regularization"].cast<double>();
        g.gate = s["gate"].cast<double>();
        g.gate_adaptive = s["gate_adaptive"].cast<bool>();
        c.leader_contact = c.leader.arm.frame_index(s["contact_frame"].cast<int>());
        const py::list predictions = s["predictions"].cast<py::list>();
        x->predictions.reserve(predictions.size());
        for (const py::handle item : predictions)
        {
          const py::dict p = item.cast<py::dict>();
          const int role = p["role"].cast<int>();
          const bool leader = role == 0;
          x->predictions.emplace_back(
            leader ? c.leader.arm : c.follower.arm,
            leader ? c.law.blocks_leader : c.law.blocks_follower,
            leader ? c.law.leader_columns : c.law.follower_columns, c.period, g.coefficient,
            vector_of(p["nominal"].cast<Array>()));
          x->roles.push_back(role);
          resume_prediction(x->predictions.back(), p);
        }
        if (!s["held"].is_none())
        {
          const py::tuple held = s["held"].cast<py::tuple>();
          x->held_leader = vector_of(held[0].cast<Array>());
          x->held_follower = vector_of(held[1].cast<Array>());
          x->held = true;
        }
        x->projection = !project.is_none();
        for (const py::handle item : bodies)
          x->bodies.push_back(consistent_body(item.cast<py::dict>()));
        if (x->projection)
          x->project = projection_hook(project.cast<py::function>(), sizes());
        c.extended = std::move(x);
      }

      /// ``extended``'s state from Python, its terms as set_extended made them: each
      /// prediction's filter and last sample, the held torques (or None); the projection
      /// count starts again from zero.
      void resume_extended(const py::list & predictions, const py::object & held)
      {
        Extended * x = loop.controller.extended.get();
        if (x == nullptr)
          throw std::invalid_argument("resume_extended: the controller is not extended");
        if (predictions.size() != x->predictions.size())
          throw std::invalid_argument("resume_extended: one state per prediction");
        for (std::size_t k = 0; k < x->predictions.size(); ++k)
        {
          MomentumPrediction & p = x->predictions[k];
          p.has_previous = false;
          resume_prediction(p, predictions[k].cast<py::dict>());
        }
        x->held = !held.is_none();
        if (x->held)
        {
          const py::tuple torques = held.cast<py::tuple>();
          x->held_leader = vector_of(torques[0].cast<Array>());
          x->held_follower = vector_of(torques[1].cast<Array>());
        }
        x->projections = 0;
      }

      /// Where ``extended``'s state ended: projections, the gate's weights, the held
      /// torques and each prediction's filter and last sample.
      py::dict extended_state() const
      {
        py::dict out;
        const Extended * x = loop.controller.extended.get();
        if (x == nullptr)
          return out;
        out["projections"] = x->projections;
        out["weights"] = py::make_tuple(x->weights[0], x->weights[1]);
        out["held"] = x->held ? py::object(py::make_tuple(
                                  array_of(x->held_leader), array_of(x->held_follower)))
                              : py::object(py::none());
        py::list predictions;
        for (const MomentumPrediction & p : x->predictions)
        {
          py::dict d;
          d["Phi"] = matrix_of(p.Phi);
          d["offset"] = array_of(p.offset);
          const MomentumSample & v = p.previous;
          d["previous"] = p.has_previous
                            ? py::object(py::make_tuple(
                                array_of(v.p), array_of(v.beta), matrix_of(v.Y_p),
                                matrix_of(v.Y_b), array_of(v.f)))
                            : py::object(py::none());
          predictions.append(d);
        }
        out["predictions"] = predictions;
        return out;
      }

      /// One period of the controller alone, its plant idle (coopctrl.compiled's
      /// CoreController): from a measurement and the object's path row (x, xd, xdd) and
      /// F_da row (F, Fd, Fdd) at its time. Returns (0, "", (tau_b, tau_a, q_db, F_da, X, Y,
      /// U, Phat before the update)), or a Stop's (kind, message, None).
      py::tuple control(
        double t, const Array & q_b, const Array & v_b, const Array & q_a, const Array & v_a,
        const Array & wrench, const Array & rate, const Array & path_row, const Array & force_row)
      {
        Controller & c = loop.controller;
        const int d = c.task.dim(), nb = c.leader.arm.nv(), na = c.follower.arm.nv();
        Measurement m;
        m.t = t;
        m.q_leader = Eigen::Map<const VecX>(data_of(q_b, c.leader.arm.nq(), "q_leader"), q_b.size());
        m.v_leader = Eigen::Map<const VecX>(data_of(v_b, nb, "v_leader"), nb);
        m.q_follower =
          Eigen::Map<const VecX>(data_of(q_a, c.follower.arm.nq(), "q_follower"), q_a.size());
        m.v_follower = Eigen::Map<const VecX>(data_of(v_a, na, "v_follower"), na);
        m.wrench = Eigen::Map<const VecX>(data_of(wrench, d, "wrench"), d);
        m.wrench_rate = Eigen::Map<const VecX>(data_of(rate, d, "wrench_rate"), d);
        VecX estimate(c.law.nominal.size());
        const double * path = c.path;
        const double * force = c.force;
        c.path = data_of(path_row, 3 * d, "path");
        c.force = data_of(force_row, 3 * d, "force");
        struct Restore // the run's inputs again, however the step ends
        {
          Controller & c;
          const double *path, *force;
          ~Restore()
          {
            c.path = path;
            c.force = force;
          }
        } restore{c, path, force};
        try
        {
          const Output & out = c.step(m, 0, estimate.data());
          return py::make_tuple(
            0, "",
            py::make_tuple(
              array_of(out.tau_leader), array_of(out.tau_follower), array_of(out.q_desired),
              array_of(out.wrench_desired), array_of(out.X), array_of(out.Y), array_of(out.U),
              array_of(estimate)));
        }
        catch (const Stop & stop)
        {
          return py::make_tuple((int)stop.kind, stop.message, py::none());
        }
      }

    };

    /// The plant's step (Plant::step) with this step's disturbances: ``at`` at each
    /// substep's start and the step's end (substeps + 1 rows of n), ``mid`` at each
    /// substep's middle, both empty for none. Returns "" or the divergence's message (the
    /// plant then holds the state it stopped at).
    std::string step_plant(
      Plant & plant, const Array & tau, double duration, const Array & at, const Array & mid)
    {
      const int n = plant.nb + plant.na;
      if (at.size() != 0 && (at.size() != n * (plant.substeps + 1) || mid.size() != n * plant.substeps))
        throw std::invalid_argument("disturbance rows do not match the substeps");
      data_of(tau, n, "tau");
      plant.disturbance_at = at.size() ? at.data() : nullptr;
      plant.disturbance_mid = at.size() ? mid.data() : nullptr;
      plant.substep_index = 0;
      std::string message;
      try
      {
        plant.step(vector_of(tau), duration);
      }
      catch (const Stop & stop)
      {
        message = stop.message;
      }
      plant.disturbance_at = plant.disturbance_mid = nullptr;
      return message;
    }

    py::dict counts_of(const ArmModel & arm)
    {
      py::dict out;
      for (int k = 0; k < kCallKinds; ++k)
        out[kCallNames[k]] = arm.calls[k];
      return out;
    }

    std::array<long long, kCallKinds> counts_from(const py::dict & counts)
    {
      std::array<long long, kCallKinds> out{};
      for (int k = 0; k < kCallKinds; ++k)
        if (counts.contains(kCallNames[k]))
          out[k] = counts[kCallNames[k]].cast<long long>();
      return out;
    }

    /// The joints ``free`` names (None: all of ``arm``'s), checked: distinct indices in v.
    std::vector<int> free_joints_of(const ArmModel & arm, const py::object & free)
    {
      std::vector<int> columns;
      if (free.is_none())
        for (int i = 0; i < arm.nv(); ++i)
          columns.push_back(i);
      else
        columns = free.cast<std::vector<int>>();
      std::vector<bool> seen(arm.nv(), false);
      for (const int c : columns)
      {
        if (c < 0 || c >= arm.nv() || seen[c])
          throw std::invalid_argument(format(
            "free: joint %d is not one of the %d joints, or named twice", c, arm.nv()));
        seen[c] = true;
      }
      if (columns.empty())
        throw std::invalid_argument("free: no joint to move");
      return columns;
    }

    /// The core's leader reference (core/reference.hpp) on its own, on the twin ``arm`` of
    /// the nominal leader, for reference.py's LeaderReference and SpatialLeaderReference.
    struct BoundReference
    {
      ArmModel & arm;
      LeaderReference reference;

      BoundReference(
        ArmModel & arm_, int k, bool spatial, const Array & tool_in_object, const py::object & free)
      : arm(arm_),
        reference(
          arm_, arm_.frame_index(k), TaskSpace{spatial},
          se3(data_of(tool_in_object, 16, "tool_in_object")))
      {
        reference.free = free_joints_of(arm_, free);
        if ((int)reference.free.size() != reference.task.dim())
          throw std::invalid_argument(format(
            "free: the %d-D task needs %d free joints, got %d", reference.task.dim(),
            reference.task.dim(), (int)reference.free.size()));
      }

      /// (0, "", (q_db, qd_db, qdd_db)) at t for the object's motion, or (kind, message,
      /// None) when the IK or the Jacobian's inverse fails: after an IK failure the
      /// reference is unchanged; after a singular Jacobian q_guess is the solution found
      /// (known, with no new row of the Stormer start).
      py::tuple evaluate(double t, const Array & x, const Array & xd, const Array & xdd)
      {
        const int d = reference.task.dim();
        const VecX x_ = sized(x, d, "x"), xd_ = sized(xd, d, "xd"), xdd_ = sized(xdd, d, "xdd");
        try
        {
          reference.evaluate(t, x_.data(), xd_.data(), xdd_.data(), q_, qd_, qdd_);
        }
        catch (const Stop & stop)
        {
          return py::make_tuple((int)stop.kind, stop.message, py::none());
        }
        return py::make_tuple(
          0, "", py::make_tuple(array_of(q_), array_of(qd_), array_of(qdd_)));
      }

    private:
      VecX q_, qd_, qdd_;
    };

    /// The core's follower law (eq 18) on ``arm`` with the kinematics given, for
    /// FollowerForceControl's methods (control/follower.py).
    struct BoundFollower
    {
      ArmModel & arm;
      FollowerLaw law;
      long dim;
      bool kinematics = false; // set_kinematics called
      bool has_jacobian = false; // ... with J (torque needs it, for J^T F_a)

      BoundFollower(
        ArmModel & arm_, const Array & stiffness, double K_df, double K_pf, double K_p,
        double K_d, const py::object & rest)
      : arm(arm_), law(arm_, -1, TaskSpace{stiffness.size() == 6}), dim(stiffness.size())
      {
        if (stiffness.ndim() != 1 || (dim != 3 && dim != 6))
          throw std::invalid_argument(format(
            "stiffness: expected 3 (planar) or 6 (spatial) numbers, got %s",
            shape_text(stiffness).c_str()));
        law.stiffness = vector_of(stiffness);
        law.compliance = law.stiffness.cwiseInverse();
        law.K_df = K_df;
        law.K_pf = K_pf;
        law.posture_K_p = K_p;
        law.posture_K_d = K_d;
        if (law.redundant)
        {
          if (rest.is_none())
            throw std::invalid_argument("rest: a redundant follower needs q_rest");
          law.rest = sized(rest.cast<Array>(), arm.nv(), "rest");
        }
      }

      /// J may be None for a square arm (only torque reads it, for J^T F_a).
      void set_kinematics(
        const Array & q, const py::object & J, const Array & J_inv, const Array & J_dot,
        const py::object & null)
      {
        const long n = arm.nv();
        if (J.is_none() && law.redundant && null.is_none())
          throw std::invalid_argument("J: a redundant follower's N = I - J^+ J needs J (or null)");
        const MatX jacobian =
          J.is_none() ? MatX::Zero(dim, n) : shaped(J.cast<Array>(), dim, n, "J");
        const MatX N = null.is_none() ? MatX() : shaped(null.cast<Array>(), n, n, "null");
        law.set_kinematics(
          sized(q, arm.nq(), "q"), jacobian, shaped(J_inv, n, dim, "J_inv"),
          shaped(J_dot, dim, n, "J_dot"), null.is_none() ? nullptr : &N);
        kinematics = true;
        has_jacobian = !J.is_none();
      }

      void require_kinematics() const
      {
        if (!kinematics)
          throw std::invalid_argument("FollowerLaw: call set_kinematics first");
      }
    };

    /// The laws one at a time, for the Python classes' default methods (control/*.py)
    /// and the inverse kinematics (kinematics.py): the equations are the core's, written
    /// once.
    void bind_single_steps(py::module_ & m)
    {
      m.def(
        "leader_torque",
        [](ArmModel & arm, double K_db, double K_pb, const Array & q, const Array & v,
           const Array & qdd_d, const Array & E, const Array & E_dot, const Array & U) {
          const long n = arm.nv();
          LeaderLaw law{arm, K_db, K_pb, VecX()};
          VecX tau;
          law.torque(
            sized(q, arm.nq(), "q"), sized(v, n, "v"), sized(qdd_d, n, "qdd_d"), sized(E, n, "E"),
            sized(E_dot, n, "E_dot"), sized(U, n, "U"), tau);
          return array_of(tau);
        },
        py::arg("arm"), py::arg("K_db"), py::arg("K_pb"), py::arg("q"), py::arg("v"),
        py::arg("qdd_d"), py::arg("E"), py::arg("E_dot"), py::arg("U"),
        "tau_b of eq 7 (core/leader_law.hpp) on the twin ``arm`` of the nominal leader");
      py::class_<BoundFollower>(m, "FollowerLaw")
        .def(
          py::init<ArmModel &, const Array &, double, double, double, double, const py::object &>(),
          py::arg("arm"), py::arg("stiffness"), py::arg("K_df"), py::arg("K_pf"), py::arg("K_p"),
          py::arg("K_d"), py::arg("rest"), py::keep_alive<1, 2>())
        .def(
          "set_kinematics", &BoundFollower::set_kinematics, py::arg("q"), py::arg("J"),
          py::arg("J_inv"), py::arg("J_dot"), py::arg("null") = py::none())
        .def(
          "joint_acceleration",
          [](BoundFollower & f, const Array & force_acc, const Array & wrench_rate,
             const Array & v) {
            f.require_kinematics();
            VecX beta;
            f.law.joint_acceleration(
              sized(force_acc, f.dim, "force_acc"), sized(wrench_rate, f.dim, "wrench_rate"),
              sized(v, f.arm.nv(), "v"), beta);
            return array_of(beta);
          },
          py::arg("force_acc"), py::arg("wrench_rate"), py::arg("v"),
          "beta of eq 18 (core/follower_law.hpp) at the kinematics set")
        .def(
          "torque",
          [](BoundFollower & f, const Array & q, const Array & v, const Array & wrench,
             const Array & wrench_rate, const Array & force_acc_d, const Array & E_f,
             const Array & E_f_dot, const Array & U) {
            f.require_kinematics();
            if (!f.has_jacobian)
              throw std::invalid_argument("FollowerLaw.torque: set_kinematics was given no J");
            const long m = f.dim;
            VecX tau;
            f.law.torque(
              sized(q, f.arm.nq(), "q"), sized(v, f.arm.nv(), "v"), sized(wrench, m, "wrench"),
              sized(wrench_rate, m, "wrench_rate"), sized(force_acc_d, m, "force_acc_d"),
              sized(E_f, m, "E_f"), sized(E_f_dot, m, "E_f_dot"), sized(U, m, "U"), tau);
            return array_of(tau);
          },
          py::arg("q"), py::arg("v"), py::arg("wrench"), py::arg("wrench_rate"),
          py::arg("force_acc_d"), py::arg("E_f"), py::arg("E_f_dot"), py::arg("U"),
          "tau_a of eq 18 (core/follower_law.hpp) at the kinematics set");
      py::class_<BoundReference>(m, "LeaderReference")
        .def(
          py::init<ArmModel &, int, bool, const Array &, const py::object &>(), py::arg("arm"),
          py::arg("k"), py::arg("spatial"), py::arg("tool_in_object"), py::arg("free"),
          py::keep_alive<1, 2>())
        .def("evaluate", &BoundReference::evaluate, py::arg("t"), py::arg("x"), py::arg("xd"),
             py::arg("xdd"),
             "(failure, message, (q_db, qd_db, qdd_db)) at t for the object's x, xd, xdd")
        .def(
          "restart",
          [](BoundReference & b, const Array & q) {
            b.reference.restart(sized(q, b.arm.nq(), "q_guess"));
          },
          py::arg("q"), "start the next IK from q, with no last solution and no rows")
        .def(
          "restore",
          [](BoundReference & b, const Array & q, const Array & history) {
            restore_reference(b.reference, q, history);
          },
          py::arg("q"), py::arg("history"),
          "q as the last solution, with the Stormer start's latest rows (t, q, qd, qdd)")
        .def(
          "state", [](const BoundReference & b) { return reference_state_of(b.reference); },
          "(q_guess, known, history): what restore takes back");
      m.def(
        "tool_motion",
        [](bool spatial, const Array & tool_in_object, const Array & x, const Array & xd,
           const Array & xdd) {
          const TaskSpace task{spatial};
          const int d = task.dim();
          const VecX x_ = sized(x, d, "x"), xd_ = sized(xd, d, "xd"), xdd_ = sized(xdd, d, "xdd");
          FrameMotion out;
          tool_motion(
            task, se3(data_of(tool_in_object, 16, "tool_in_object")), x_.data(), xd_.data(),
            xdd_.data(), out);
          // The plane's motion is a task pose, space's a placement (FrameMotion).
          return py::make_tuple(
            spatial ? py::object(matrix_of(out.placement.toHomogeneousMatrix())) : py::none(),
            spatial ? py::none() : py::object(array_of(out.pose)), array_of(out.rate),
            array_of(out.acceleration));
        },
        py::arg("spatial"), py::arg("tool_in_object"), py::arg("x"), py::arg("xd"), py::arg("xdd"),
        "The leader's tool for the object's x, xd, xdd (core/task_space.hpp tool_motion):"
        " (placement 4x4 in space else None, task pose in the plane else None, twist,"
        " acceleration)");
      m.def(
        "task_inverse",
        [](const Array & J, const std::string & what, double min_sigma) -> py::tuple {
          if (J.ndim() != 2 || J.shape(0) > J.shape(1) || J.shape(0) < 1)
            throw std::invalid_argument(
              format("J: expected a square or wide matrix, got %s", shape_text(J).c_str()));
          const MatX M = rows_of(J, (int)J.shape(1), "J");
          try
          {
            MatX inverse;
            task_inverse(M, [&what] { return what; }, inverse, min_sigma);
            return py::make_tuple(matrix_of(inverse), "");
          }
          catch (const Stop & stop)
          {
            return py::make_tuple(py::none(), stop.message);
          }
        },
        py::arg("J"), py::arg("what"), py::arg("min_sigma") = kMinSigma,
        "(J^-1 of a square J or the damped J^+ of a wide one, \"\"), or (None, why it is"
        " singular) (core/linalg.hpp task_inverse)");
      m.attr("DAMPING_SIGMA") = kDampingSigma;
      m.attr("MAX_DAMPING") = kMaxDamping;
      m.def(
        "robust_term",
        [](double eps, double b1, double b2, double b3, const Array & mu, const Array & X,
           const Array & Y) {
          const RobustGains gains{eps, b1, b2, b3};
          VecX U;
          gains.control(
            vector_arg(mu, "mu"), sized(X, mu.size(), "X"), sized(Y, mu.size(), "Y"), U);
          return array_of(U);
        },
        py::arg("eps"), py::arg("b1"), py::arg("b2"), py::arg("b3"), py::arg("mu"), py::arg("X"),
        py::arg("Y"), "U of eq 31 with rho of eq 33 (core/robust.hpp) for one arm");
      m.def(
        "robust_bound",
        [](double b1, double b2, double b3, const Array & X, const Array & Y) {
          const RobustGains gains{1.0, b1, b2, b3};
          return gains.bound(vector_arg(X, "X"), sized(Y, X.size(), "Y"));
        },
        py::arg("b1"), py::arg("b2"), py::arg("b3"), py::arg("X"), py::arg("Y"),
        "rho of eq 33 (core/robust.hpp) for one arm's error X and its rate Y");
      m.def(
        "adaptive_step",
        [](const Array & estimate, const Array & rates, const Array & projected, double dt) {
          AdaptiveLaw law;
          law.estimate = vector_arg(estimate, "estimate");
          law.rates = sized(rates, estimate.size(), "rates");
          law.advance(sized(projected, estimate.size(), "projected"), dt);
          return array_of(law.estimate);
        },
        py::arg("estimate"), py::arg("rates"), py::arg("projected"), py::arg("dt"),
        "Phat after one Euler step of eq 29 (core/adaptive.hpp) for a known W^T mu");
      m.def(
        "newton_ik",
        [](ArmModel & arm, int k, bool spatial, const Array & goal, const Array & target,
           const Array & q0, const py::object & free, double tolerance, int max_iterations,
           const py::object & lower, const py::object & upper) {
          const TaskSpace task{spatial};
          const int frame = arm.frame_index(k);
          if (max_iterations < 1)
            throw std::invalid_argument(
              format("max_iterations: expected at least 1, got %d", max_iterations));
          const std::vector<int> columns = free_joints_of(arm, free);
          if (lower.is_none() != upper.is_none())
            throw std::invalid_argument("lower, upper: give both limits or neither");
          const VecX aim = spatial ? VecX() : sized(goal, 3, "goal");
          const SE3 placed = spatial ? se3(data_of(target, 16, "target")) : SE3::Identity();
          VecX q = sized(q0, arm.nq(), "q");
          VecX low, high;
          const bool clamped = !lower.is_none() && !upper.is_none();
          if (clamped)
          {
            low = sized(lower.cast<Array>(), arm.nq(), "lower");
            high = sized(upper.cast<Array>(), arm.nq(), "upper");
          }
          SE3 placement;
          MatX J;
          VecX error;
          NewtonScratch scratch;
          const bool solved = newton_ik(
            arm, frame, task, columns, aim, placed, tolerance, max_iterations,
            clamped ? &low : nullptr, clamped ? &high : nullptr, q, placement, J, error, false,
            scratch);
          return py::make_tuple(
            solved, array_of(q), matrix_of(placement.toHomogeneousMatrix()),
            array_of(task.pose(placement)), matrix_of(J), array_of(error));
        },
        py::arg("arm"), py::arg("k"), py::arg("spatial"), py::arg("goal"), py::arg("target"),
        py::arg("q"), py::arg("free"), py::arg("tolerance"), py::arg("max_iterations"),
        py::arg("lower"), py::arg("upper"),
        "Damped Newton IK of frame k (core/reference.hpp newton_ik): (solved, q, placement, task"
        " pose, task Jacobian, error) at the solution or the last iterate");
    }
  } // namespace
} // namespace coopctrl

PYBIND11_MODULE(_loop, m)
{
  using namespace coopctrl;
  m.doc() = "coopctrl's compiled closed loop (see coopctrl/compiled.py).";
  {
    py::tuple names((py::ssize_t)kLogColumns);
    for (int c = 0; c < kLogColumns; ++c)
      names[c] = kLogColumnNames[c];
    m.attr("LOG_COLUMNS") = names; // the log's row layout (core/loop.hpp, LogColumn)
  }
  {
    py::dict failures; // how a run or a step stopped (core/common.hpp, Failure)
    failures["divergence"] = (int)kDivergence;
    failures["singularity"] = (int)kSingularity;
    failures["state"] = (int)kState;
    failures["reachability"] = (int)kReachability;
    m.attr("FAILURES") = failures;
  }
  py::class_<ArmModel>(m, "ArmModel")
    .def(
      py::init(&make_arm), py::arg("types"), py::arg("parents"), py::arg("axes"),
      py::arg("placements"), py::arg("inertias"), py::arg("armature"), py::arg("gravity"),
      py::arg("frames"))
    .def(
      "set_inertias",
      [](ArmModel & arm, const Array & inertias) {
        arm.set_inertias(data_of(inertias, 10 * (arm.njoints() - 1), "inertias"));
      })
    .def("frame_index", &ArmModel::frame_index)
    .def_property_readonly("nv", &ArmModel::nv)
    .def_property_readonly("nq", &ArmModel::nq)
    .def_property_readonly("njoints", &ArmModel::njoints)
    .def("calls", &counts_of)
    .def(
      "rnea",
      [](ArmModel & arm, const Array & q, const Array & v, const Array & a) {
        return array_of(arm.rnea(vector_of(q), vector_of(v), vector_of(a)));
      })
    .def(
      "aba",
      [](ArmModel & arm, const Array & q, const Array & v, const Array & tau) {
        return array_of(arm.aba(vector_of(q), vector_of(v), vector_of(tau)));
      })
    .def(
      "aba_wrench",
      [](ArmModel & arm, const Array & q, const Array & v, const Array & tau, int k,
         const Array & wrench) {
        // qdd under tau and [f; m] at frame k's origin in world axes (Plant's sensor path).
        const VecX q_ = vector_of(q);
        arm.forward_kinematics(q_);
        const int frame = arm.frame_index(k);
        const VecX w = vector_of(wrench);
        if (w.size() != 6)
          throw std::invalid_argument("aba_wrench: the wrench needs 6 numbers [f; m]");
        const FrameWrench applied{frame, arm.frame_placement(frame), Vec6(w)};
        return array_of(arm.aba(q_, vector_of(v), vector_of(tau), &applied, 1));
      },
      py::arg("q"), py::arg("v"), py::arg("tau"), py::arg("k"), py::arg("wrench"))
    .def(
      "regressor",
      [](ArmModel & arm, const Array & q, const Array & v, const Array & a) {
        return matrix_of(arm.regressor(vector_of(q), vector_of(v), vector_of(a)));
      })
    .def(
      "body_regressors",
      [](ArmModel & arm, const Array & q, const Array & v, const Array & a,
         const std::vector<int> & joints) {
        return matrix_of(arm.body_regressors(
          vector_of(q), vector_of(v), vector_of(a), joints.data(), (int)joints.size()));
      },
      py::arg("q"), py::arg("v"), py::arg("a"), py::arg("joints"))
    .def(
      "frame_poses",
      [](ArmModel & arm, int k, bool spatial, const Array & q) {
        return matrix_of(frame_poses(arm, arm.frame_index(k), TaskSpace{spatial}, rows_of(q, arm.nq(), "q")));
      },
      py::arg("k"), py::arg("spatial"), py::arg("q"))
    .def(
      "frame_kinematics",
      [](ArmModel & arm, int k, const Array & q) {
        const int frame = arm.frame_index(k);
        arm.jacobians(vector_of(q));
        const SE3 M = arm.frame_placement(frame);
        Mat6X J(6, arm.nv());
        arm.frame_jacobian(frame, J);
        return py::make_tuple(matrix_of(M.toHomogeneousMatrix()), matrix_of(J));
      });
  bind_single_steps(m);
  m.def(
    "eq34",
    [](ArmModel & true_leader, ArmModel & nominal_leader, ArmModel & true_follower,
       ArmModel & nominal_follower, int tool_k, bool spatial, const Array & stiffness,
       const Array & q_b, const Array & q_a) {
      return matrix_of(eq34(
        true_leader, nominal_leader, true_follower, nominal_follower,
        nominal_follower.frame_index(tool_k), TaskSpace{spatial}, vector_of(stiffness),
        rows_of(q_b, nominal_leader.nq(), "q_b"), rows_of(q_a, nominal_follower.nq(), "q_a")));
    },
    "eq 34 (leader, follower) at each row of q_b, q_a, from the true and nominal models");
  m.def(
    "consistent",
    [](const py::list & bodies, const Array & estimate) {
      std::vector<ConsistentBody> described;
      for (const py::handle item : bodies)
        described.push_back(consistent_body(item.cast<py::dict>()));
      ConsistencyScratch scratch;
      return consistent(described, vector_of(estimate), scratch);
    },
    py::arg("bodies"), py::arg("estimate"),
    "Whether an estimate passes term 3's test (ConsistentSet.inequalities' bodies)");
  py::class_<Plant>(m, "Plant")
    .def(
      py::init([](ArmModel & both, int leader_nv, int tool_k, int contact_k, bool spatial) {
        return new Plant(
          both, leader_nv, both.frame_index(tool_k), both.frame_index(contact_k),
          TaskSpace{spatial});
      }),
      py::arg("both"), py::arg("leader_nv"), py::arg("tool"), py::arg("contact"),
      py::arg("spatial"), py::keep_alive<1, 2>(),
      "The plant (core/plant.hpp) on the twin of both arms; tool and contact are the "
      "twin's frames by their order (frame_index)")
    .def_property(
      "stiffness", [](const Plant & p) { return array_of(p.stiffness); },
      [](Plant & p, const Array & k) {
        p.stiffness = Eigen::Map<const VecX>(data_of(k, p.task.dim(), "stiffness"), p.task.dim());
      })
    .def_property(
      "substeps", [](const Plant & p) { return p.substeps; },
      [](Plant & p, int substeps) {
        if (substeps < 1)
          throw std::invalid_argument("substeps must be >= 1");
        p.substeps = substeps;
      })
    .def_readwrite("max_speed", &Plant::max_speed)
    .def_readwrite("max_deflection", &Plant::max_deflection)
    .def_readwrite("time", &Plant::time)
    .def(
      "set_state",
      [](Plant & p, const Array & state, double t) { p.set_state(vector_of(state), t); },
      py::arg("state"), py::arg("t"))
    .def("state", [](const Plant & p) { return array_of(p.state); })
    .def(
      "measure",
      [](const Plant & p) {
        Measurement m;
        p.measure(m);
        return py::make_tuple(array_of(m.wrench), array_of(m.wrench_rate));
      },
      "F_a and dF_a/dt at the state (eq 16)")
    .def(
      "sensor",
      [](Plant & p, const Array & state) {
        const VecX x = vector_of(state);
        if (x.size() != 2 * (p.nb + p.na))
          throw std::invalid_argument("sensor: expected [q_b, q_a, v_b, v_a]");
        Sensor s;
        p.kinematics(x.head(p.nb + p.na), s);
        return py::make_tuple(array_of(s.wrench), array_of(p.rate(s, x)), matrix_of(s.relative));
      },
      py::arg("state"), "F_a, dF_a/dt and J_a - J_c (task rows, columns [q_b, q_a]) at a state")
    .def(
      "derivative",
      [](Plant & p, const Array & state, const Array & torque) {
        VecX out(state.size());
        p.derivative(vector_of(state), vector_of(torque), out);
        return array_of(out);
      },
      py::arg("state"), py::arg("torque"), "[v; qdd] under the joint torques (eq 1, 6, 16)")
    .def(
      "step", &step_plant, py::arg("tau"), py::arg("duration"), py::arg("at"), py::arg("mid"))
    .def("calls", [](const Plant & p) { return counts_of(p.both); });
  py::class_<PyLoop>(m, "Loop")
    .def(
      py::init<
        ArmModel &, int, int, ArmModel &, int, ArmModel &, int, bool, const Array &,
        const py::dict &>(),
      py::keep_alive<1, 2>(), py::keep_alive<1, 5>(), py::keep_alive<1, 7>())
    .def(
      "set_state",
      [](PyLoop & self, const Array & state, double t) {
        self.loop.plant.set_state(vector_of(state), t);
      })
    .def("state", [](const PyLoop & self) { return array_of(self.loop.plant.state); })
    .def_property_readonly("time", [](const PyLoop & self) { return self.loop.plant.time; })
    .def(
      "take_reference",
      [](PyLoop & self, const BoundReference & from) {
        self.loop.controller.reference.continue_from(from.reference);
      },
      py::arg("reference"), "continue the controller's reference from a _loop.LeaderReference")
    .def(
      "give_reference",
      [](const PyLoop & self, BoundReference & to) {
        to.reference.continue_from(self.loop.controller.reference);
      },
      py::arg("reference"), "leave a _loop.LeaderReference where the controller's stands")
    .def("estimate", [](const PyLoop & self) { return array_of(self.loop.controller.law.estimate); })
    .def(
      "set_estimate",
      [](PyLoop & self, const Array & estimate) {
        AdaptiveLaw & law = self.loop.controller.law;
        const long p = law.nominal.size();
        law.estimate = Eigen::Map<const VecX>(data_of(estimate, p, "estimate"), p);
      },
      py::arg("estimate"))
    .def(
      "control", &PyLoop::control, py::arg("t"), py::arg("q_leader"), py::arg("v_leader"),
      py::arg("q_follower"), py::arg("v_follower"), py::arg("wrench"), py::arg("wrench_rate"),
      py::arg("path"), py::arg("force"))
    .def("columns", [](const PyLoop & self) { return self.loop.columns(); })
    .def("set_inputs", &PyLoop::set_inputs)
    .def(
      "set_hooks", &PyLoop::set_hooks, py::arg("callables"), py::arg("stopping") = py::tuple())
    .def("set_plant", &PyLoop::set_plant, py::arg("plant"), py::arg("divergence"))
    .def("set_uncertainty", &PyLoop::set_uncertainty, py::arg("settings"))
    .def(
      "set_extended", &PyLoop::set_extended, py::arg("settings"), py::arg("bodies"),
      py::arg("project"))
    .def("extended_state", &PyLoop::extended_state)
    .def("resume_extended", &PyLoop::resume_extended, py::arg("predictions"), py::arg("held"))
    .def(
      "run", &PyLoop::run, py::arg("first"), py::arg("last"), py::arg("log").noconvert(),
      py::arg("timing") = py::none())
    .def(
      "calls",
      [](PyLoop & self) {
        return py::make_tuple(
          counts_of(self.loop.controller.leader.arm), counts_of(self.loop.controller.follower.arm),
          counts_of(self.loop.plant.both));
      })
    .def(
      "floor_calls",
      [](PyLoop & self, const py::tuple & counts, int iterations) {
        std::vector<std::array<long long, kCallKinds>> per_model;
        for (const py::handle item : counts)
          per_model.push_back(counts_from(item.cast<py::dict>()));
        const std::vector<double> ns = self.loop.floor_calls(per_model, iterations);
        return Array(ns.size(), ns.data());
      },
      py::arg("counts"), py::arg("iterations"));
}
