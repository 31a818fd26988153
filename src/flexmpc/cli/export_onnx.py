"""``flexmpc export-onnx``: the identified NARX model as an ONNX graph (one step, float64)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from flexmpc.control.specs import ONNX_EXPORTABLE

HELP = """Write one step of the identified NARX map, its [-1, 1] scaling included, as an ONNX
graph in double precision: inputs y_past_N (batch, 2 n_y: y(k-1), ..., y(k-n_y), inner and
outer, N) and u_past_V (batch, 2 n_u: u(k-1), ..., u(k-n_u), V); output y_next_N (batch, 2), N:
the model of """ + ", ".join(ONNX_EXPORTABLE) + """.
Needs the onnx package (pip install 'flexmpc[onnx]'); with onnxruntime installed too, the file
written is evaluated once against the model and the largest relative difference printed.

Examples:

  flexmpc export-onnx --model m.npz --out m.onnx
"""


def register(app: typer.Typer) -> None:
    @app.command("export-onnx", help=HELP)
    def export_onnx_cmd(
        model: Annotated[Path, typer.Option(help="identified model, .npz")],
        out: Annotated[Path, typer.Option(help="ONNX file to write, .onnx")],
    ) -> None:
        import importlib.util

        import numpy as np

        from flexmpc.cli._common import check_outputs, load_model
        from flexmpc.codegen.onnx_narx import export_onnx, narx_windows, onnx_predict
        from flexmpc.errors import InputError

        if model.suffix.lower() != ".npz":
            raise InputError(f"--model {str(model)!r} must end in .npz")
        check_outputs({"--model": model}, {"--out": (out, (".onnx",))})
        net = load_model(model)
        if importlib.util.find_spec("onnx") is None:
            raise InputError("export-onnx needs the onnx package: pip install 'flexmpc[onnx]'")
        export_onnx(net, out)
        typer.echo(f"-> {out}")
        if importlib.util.find_spec("onnxruntime") is not None:
            # a check on points spread over the model's identification box
            rng = np.random.default_rng(0)
            sc = net.scaler_
            n = 256 + net.max_lag
            u = rng.uniform(sc.u_min_, sc.u_max_, size=(n, 2))
            y = rng.uniform(sc.y_min_, sc.y_max_, size=(n, 2))
            yp, up = narx_windows(u, y, net.n_y, net.n_u)
            got = onnx_predict(out, yp, up)
            want = net.predict(u, y)
            rel = float(np.max(np.abs(got - want) / np.maximum(np.abs(want), 1e-12)))
            typer.echo(f"onnxruntime matches the model to {rel:.1e} relative on {len(want)} points")
