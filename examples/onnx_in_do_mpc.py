"""The identified model as ONNX, loaded into CasADi and controlling the twin from do-mpc.

1. identify the twin and write the model as ONNX (as ``flexmpc export-onnx`` does);
2. translate the ONNX graph node by node into a CasADi function (exact derivatives for IPOPT)
   and check it against onnxruntime;
3. build a do-mpc discrete-time model from it (state: the last two forces and the last
   command), an MPC tracking a force step with an output-bias estimate, and run it in closed
   loop against the twin.

Needs do-mpc (``pip install 'flexmpc[examples]'``); without it the script says so and stops.

    python examples/onnx_in_do_mpc.py [--samples 20000] [--duration-s 4] [--out examples_out]
"""

import argparse
import sys
import warnings
from pathlib import Path

import numpy as np

import flexmpc

try:
    import casadi as ca
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # do-mpc warns that its optional PyTorch part is absent
        import do_mpc
    import onnx
    from onnx import numpy_helper
except ImportError as exc:
    print(f"skipped: {exc.name} is not installed (pip install 'flexmpc[examples]')")
    sys.exit(0)

from flexmpc.codegen.onnx_narx import narx_windows, onnx_predict
from flexmpc.control import ControllerInfo

try:  # do-mpc calls numpy on casadi values; keep casadi's long-standing result types, quietly
    ca.GlobalOptions.setNumpyMode(-1)
except AttributeError:  # casadi before 3.7.3 has no such switch (nor the warning)
    pass


def onnx_to_casadi(path: Path) -> ca.Function:
    """A CasADi function of the ONNX graph: row vectors in, row vector out."""
    graph = onnx.load(str(path)).graph
    values = {}
    for t in graph.initializer:
        a = numpy_helper.to_array(t)
        values[t.name] = ca.DM(a if a.ndim == 2 else a[None, :])  # 1-D: a row, as it broadcasts
    inputs = []
    for v in graph.input:
        width = v.type.tensor_type.shape.dim[1].dim_value
        values[v.name] = ca.SX.sym(v.name, 1, width)
        inputs.append(values[v.name])
    ops = {"Mul": lambda a, b: a * b, "Add": lambda a, b: a + b, "Tanh": ca.tanh,
           "MatMul": ca.mtimes, "Concat": ca.horzcat}
    for node in graph.node:
        values[node.output[0]] = ops[node.op_type](*(values[i] for i in node.input))
    outputs = [values[o.name] for o in graph.output]
    return ca.Function("narx_step", inputs, outputs, [v.name for v in graph.input],
                       [o.name for o in graph.output])


parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--samples", type=int, default=20_000)
parser.add_argument("--duration-s", type=float, default=4.0)
parser.add_argument("--out", type=Path, default=Path("examples_out"))
args = parser.parse_args()
args.out.mkdir(parents=True, exist_ok=True)

# 1. identify and export -------------------------------------------------------------------
twin = flexmpc.FlexurePrinterTwin(seed=0)
ident = flexmpc.identify_on_plant(twin, n_samples=args.samples, seed=0)
net = ident.model
assert (net.n_y, net.n_u) == (2, 2), "this example's state layout is for the paper's lags"
path = flexmpc.export_onnx(net, args.out / "model.onnx")
print("->", path)

# 2. ONNX -> CasADi, checked against onnxruntime on the test split ---------------------------
f = onnx_to_casadi(path)
y_past, u_past = narx_windows(ident.test.u, ident.test.y, net.n_y, net.n_u)
ort = onnx_predict(path, y_past, u_past)
cas = np.vstack([np.asarray(f(y_past[i], u_past[i])) for i in range(0, len(y_past), 10)])
rel = np.max(np.abs(cas - ort[::10]) / np.abs(ort[::10]))
print(f"CasADi function of the ONNX graph matches onnxruntime to {rel:.1e} relative")

# 3. do-mpc: model, MPC, closed loop on the twin -------------------------------------------
dt = twin.control_period_s
model = do_mpc.model.Model("discrete")
y1 = model.set_variable("_x", "y1", shape=(2, 1))          # y(k), N
y2 = model.set_variable("_x", "y2", shape=(2, 1))          # y(k-1), N
u_prev = model.set_variable("_x", "u_prev", shape=(2, 1))  # u(k-1), V
u = model.set_variable("_u", "u", shape=(2, 1))            # u(k), V
model.set_variable("_tvp", "ref", shape=(2, 1))
model.set_variable("_tvp", "bias", shape=(2, 1))           # measured minus predicted force, N
model.set_rhs("y1", f(ca.horzcat(y1.T, y2.T), ca.horzcat(u.T, u_prev.T)).T)
model.set_rhs("y2", y1)
model.set_rhs("u_prev", u)
model.setup()


class DoMPCController:
    """A do-mpc MPC on the NARX model behind flexmpc's ``Controller`` protocol, with the
    output-bias update of the adaptive NN-MPC (gain 0.3), so that ``simulate_closed_loop``
    runs it like any of flexmpc's controllers."""

    name = "do-mpc"

    def __init__(self, model, input_limits_V, horizon=7, move_weight=0.05):
        self.preview_steps = horizon
        self.mpc = do_mpc.controller.MPC(model)
        self.mpc.settings.n_horizon = horizon
        self.mpc.settings.t_step = dt
        self.mpc.settings.store_full_solution = False
        self.mpc.settings.supress_ipopt_output()
        err = model.x["y1"] + model.tvp["bias"] - model.tvp["ref"]
        self.mpc.set_objective(lterm=ca.sumsqr(err), mterm=ca.sumsqr(err))
        self.mpc.set_rterm(u=move_weight)
        self.mpc.bounds["lower", "_u", "u"] = input_limits_V[:, 0]
        self.mpc.bounds["upper", "_u", "u"] = input_limits_V[:, 1]
        self._tvp = self.mpc.get_tvp_template()
        self._preview, self._bias = np.full((horizon, 2), 12.0), np.zeros(2)
        self.mpc.set_tvp_fun(self._tvp_fun)
        self.mpc.setup()

    def _tvp_fun(self, t_now):
        for k in range(self.preview_steps + 1):  # stage k holds y(k+j): its set point r(k+j)
            self._tvp["_tvp", k, "ref"] = self._preview[max(k - 1, 0)]
            self._tvp["_tvp", k, "bias"] = self._bias
        return self._tvp

    def reset(self, y_past, u_past):
        self._y_before, self._u_last = np.asarray(y_past[-2]), np.asarray(u_past[-1])
        self._bias, self._predicted = np.zeros(2), None
        self._preview = np.tile(y_past[-1], (self.preview_steps, 1))
        self.mpc.reset_history()
        self.mpc.x0 = np.r_[y_past[-1], self._y_before, self._u_last]
        self.mpc.set_initial_guess()
        self.last_info = ControllerInfo()

    def step(self, y, reference_future):
        if self._predicted is not None:
            self._bias = 0.7 * self._bias + 0.3 * (y - self._predicted)
        self._preview = np.asarray(reference_future)
        u_k = np.asarray(self.mpc.make_step(np.r_[y, self._y_before, self._u_last])).ravel()
        self._predicted = np.asarray(f(np.r_[y, self._y_before], np.r_[u_k, self._u_last])).ravel()
        stats = self.mpc.solver_stats
        self.last_info = ControllerInfo(
            iterations=int(stats["iter_count"]), prediction_N=self._predicted + self._bias,
            status="ok" if stats["success"] else str(stats["return_status"]),
        )
        self._y_before, self._u_last = np.asarray(y, dtype=float), u_k
        return u_k


controller = DoMPCController(model, twin.input_limits_V)
reference = flexmpc.StepReference(levels_N=(12.0, 13.5, 12.5), hold_s=args.duration_s / 3)
run = flexmpc.simulate_closed_loop(twin, controller, reference, seed=1)
t = run.time_s
hold = reference.hold_s
settled = (t % hold) >= min(1.0, hold / 2)  # from 1 s after each step
rmse = np.sqrt(np.mean((run.y_N[settled] - run.reference_N[settled]) ** 2, axis=0))
ok = sum(s == "ok" for s in run.status)
print(f"do-mpc with the ONNX model on the twin: RMSE {rmse[0]:.3f} / {rmse[1]:.3f} N settled; "
      f"IPOPT solved {ok} of {len(t)} steps, a step took {1e3 * np.median(run.solve_time_s):.1f} ms "
      "(median)")
print("->", run.plot(args.out / "onnx_in_do_mpc.png", title="do-mpc with the ONNX NARX model"))
