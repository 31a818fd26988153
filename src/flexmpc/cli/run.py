"""``flexmpc run``: the supervised real-time loop against a machine (OPC UA) or the twin."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from flexmpc.cli._options import (
    MAX_RUN_S,
    ControllerOpt,
    LevelOpt,
    ModelOpt,
    ReferenceOpt,
    RetractOpt,
    SeedOpt,
    UOpt,
    duration_opt,
    finite,
    settle_opt,
)
from flexmpc.errors import InputError

HELP = """The supervised real-time loop against an OPC UA machine (or the twin).

One checked command per period; on faults hold, fallback and a ramp to the retract command; the retract command last on SIGINT/SIGTERM. After a reconnect the run stays disarmed until SIGUSR1 arms it.

--machine is opc.tcp://HOST:PORT (--cert/--key of this client, --server-cert to pin the server, --user with the password in $FLEXMPC_OPCUA_PASSWORD) or "twin" for the embedded twin on the wall clock. The JSON has the keys of `flexmpc simulate` plus period_ms {p50, p99, max}, missed_deadline_share, the transitions and the final state.

Examples:

  flexmpc run --machine opc.tcp://127.0.0.1:4840 --cert pki/client_cert.der --key pki/client_key.pem --server-cert pki/server_cert.der --user operator --model model.npz --controller adaptive --duration-s 60 --json run.json

  flexmpc run --machine twin --controller constant --u-V 4.75 1.0 --duration-s 5 --log run.parquet
"""


def register(app: typer.Typer) -> None:
    @app.command("run", help=HELP)
    def run(
        machine: Annotated[str, typer.Option(help="opc.tcp://HOST:PORT or twin")],
        controller: ControllerOpt = "constant",
        model: ModelOpt = None,
        u_v: UOpt = None,
        fallback: Annotated[str, typer.Option(help="fallback controller, or none")] = "pid",
        reference: ReferenceOpt = "constant",
        level_n: LevelOpt = 12.0,
        duration_s: duration_opt("run time, s (default: until Ctrl-C)", MAX_RUN_S) = None,
        retract_v: RetractOpt = (0.0, -2.0),
        hold_periods: Annotated[
            int, typer.Option(help="bad periods held over before fallback or safe state",
                              min=1, max=1000)
        ] = 5,
        max_rate: Annotated[
            float, typer.Option("--max-rate-V-per-s", help="command rate limit, V/s (at most 1e4)",
                                callback=finite("--max-rate-V-per-s", 0.0, 1e4, lo_open=True))
        ] = 50.0,
        cert: Annotated[Path | None, typer.Option(help="client certificate (DER or PEM)")] = None,
        key: Annotated[Path | None, typer.Option(help="client private key (PEM)")] = None,
        server_cert: Annotated[
            Path | None, typer.Option(help="server certificate to pin (required unless --insecure)")
        ] = None,
        user: Annotated[str | None, typer.Option(help="OPC UA user name")] = None,
        password_file: Annotated[
            Path | None, typer.Option(help="file whose first line is the password")
        ] = None,
        insecure: Annotated[
            bool, typer.Option("--insecure", help="security policy None, no login (loopback tests only)")
        ] = False,
        timeout_s: Annotated[
            float, typer.Option(help="OPC UA request timeout, s (at most 60)",
                                callback=finite("--timeout-s", 0.0, 60.0, lo_open=True))
        ] = 1.0,
        plant: Annotated[Path | None, typer.Option(help="twin parameters (--machine twin)")] = None,
        seed: SeedOpt = 0,
        settle_s: settle_opt("rmse_settled_N counts from this time on, s") = 2.0,
        json_out: Annotated[Path | None, typer.Option("--json", help="summary JSON")] = None,
        log: Annotated[Path | None, typer.Option(help="run log, .parquet (rotated)")] = None,
        hmi: Annotated[
            str | None,
            typer.Option(help="serve the operator's web page on [HOST:]PORT (127.0.0.1 unless HOST)"),
        ] = None,
        setpoint_range_n: Annotated[
            tuple[float, float] | None,
            typer.Option("--setpoint-range-N", help="set points the HMI allows, N (default: the model's force range)"),
        ] = None,
        hmi_cert: Annotated[Path | None, typer.Option(help="HMI HTTPS certificate (flexmpc certs)")] = None,
        hmi_key: Annotated[Path | None, typer.Option(help="HMI HTTPS key (PEM)")] = None,
        insecure_http: Annotated[
            bool, typer.Option("--insecure-http", help="HMI over plain HTTP off loopback")
        ] = False,
    ) -> None:
        host, port = (None, None)
        if hmi is not None:
            from flexmpc.hmi.process import parse_bind

            host, port = parse_bind(hmi)
        execute(**{k: v for k, v in locals().items() if k not in ("hmi",)})


def execute(
    *, machine, controller, model, u_v, fallback, reference, level_n, duration_s, retract_v,
    hold_periods, max_rate, cert, key, server_cert, user, password_file, insecure, timeout_s,
    plant, seed, settle_s, json_out, log, host, port, setpoint_range_n, hmi_cert, hmi_key,
    insecure_http,
) -> None:
    """``flexmpc run`` (and ``flexmpc hmi --twin``): check everything, connect, run, report."""
    from flexmpc._io import write_json
    from flexmpc.cli._common import (
        check_outputs,
        load_model,
        load_reference,
        make_twin,
        reachable_force_N,
    )
    from flexmpc.control.registry import CONTROLLER_NAMES, make_controller
    from flexmpc.runtime.checks import MeasurementLimits
    from flexmpc.runtime.machine import SimulatedMachine
    from flexmpc.runtime.session import make_fallback, run_session
    from flexmpc.runtime.supervisor import SupervisorConfig

    # every option and file is checked here, before anything connects
    profile = Path(reference) if reference.lower().endswith(".csv") else None
    check_outputs(
        {"--model": model, "--plant": plant, "--reference": profile, "--cert": cert,
         "--key": key, "--server-cert": server_cert, "--password-file": password_file},
        {"--json": (json_out, (".json",)), "--log": (log, (".parquet",))},
    )
    if controller not in CONTROLLER_NAMES:
        raise InputError(f"--controller {controller!r} is not one of {', '.join(CONTROLLER_NAMES)}")
    if fallback != "none" and fallback not in CONTROLLER_NAMES:
        raise InputError(f"--fallback {fallback!r} is not none or one of {', '.join(CONTROLLER_NAMES)}")
    limits = MeasurementLimits()
    twin = make_twin(plant, seed=seed) if machine == "twin" else None
    # the twin's reach is known; a machine's is bounded by what its load cells may read
    reach = reachable_force_N(twin) if twin is not None else limits.range_N[1]
    ref = load_reference(reference, level_n, reach)
    net = load_model(model)
    hmi_options = None
    if host is not None:
        from flexmpc.hmi.options import HmiOptions, default_setpoint_range_N, model_info

        hmi_options = HmiOptions(
            host=host, port=port,
            setpoint_range_N=setpoint_range_n or default_setpoint_range_N(net),
            cert=hmi_cert, key=hmi_key, insecure_http=insecure_http,
            info={"controller": controller, "fallback": fallback, "machine": machine,
                  "reference": reference, "model": model_info(model, net),
                  "retract_V": list(retract_v), "log": str(log) if log else None},
        )
    elif setpoint_range_n is not None or hmi_cert or hmi_key or insecure_http:
        raise InputError("--setpoint-range-N, --hmi-cert, --hmi-key and --insecure-http need --hmi")
    make_controller(controller, model=net, u_V=u_v)  # refused now, not after connecting
    config = SupervisorConfig(
        measurement=limits, max_rate_V_per_s=max_rate, retract_V=retract_v,
        hold_periods=hold_periods,
    )
    if twin is not None:
        target = SimulatedMachine(twin, seed=seed)
    else:
        from flexmpc.runtime.opcua_client import OpcUaMachine, check_machine_url
        from flexmpc.runtime.security import ClientSecurity, read_password

        check_machine_url(machine)
        if insecure and (user is not None or password_file is not None):
            raise InputError(
                "--insecure would send the password in clear text: it takes no --user or "
                "--password-file"
            )
        password = read_password(password_file) if user is not None else None
        security = ClientSecurity(
            cert_path=cert, key_path=key, server_cert_path=server_cert, user=user,
            password=password, insecure=insecure,
        )
        target = OpcUaMachine(machine, security=security, timeout_s=timeout_s)
    from flexmpc.runtime.machine import MachineConnectionError
    from flexmpc.runtime.runner import RunAborted

    try:
        target.connect()  # the machine's limits and period shape the controllers
    except MachineConnectionError as exc:
        target.close()
        typer.echo(f"flexmpc: run failed: {exc}", err=True)
        raise SystemExit(1) from None
    opts = {"input_limits_V": target.input_limits_V, "control_period_s": target.control_period_s}
    try:
        if duration_s is not None and duration_s < target.control_period_s:
            raise InputError(
                f"--duration-s {duration_s!r} is shorter than one control period of the "
                f"machine ({target.control_period_s} s)"
            )
        ctrl = make_controller(controller, model=net, u_V=u_v, **opts)
        fb = make_fallback(fallback, net, **opts)
    except BaseException:
        target.close()
        raise
    try:
        summary = run_session(
            target, ctrl, ref, duration_s=duration_s, fallback=fb, config=config,
            log_path=log, announce=lambda line: typer.echo(line, err=True), settle_s=settle_s,
            hmi=hmi_options,
        )
    except (MachineConnectionError, RunAborted) as exc:
        typer.echo(f"flexmpc: run failed: {exc}", err=True)
        raise SystemExit(1) from None
    out = {
        "controller": controller,
        "reference": reference,
        "machine": machine,
        **summary,
    }
    if json_out is not None:
        write_json(json_out, out)
    pm = out["period_ms"]
    mean = out["mean_force_N"]
    typer.echo(
        f"final state {out['final_state']}; mean force {mean[0]} / {mean[1]} N; period p50 "
        f"{pm['p50']} ms, p99 {pm['p99']} ms, max {pm['max']} ms; missed deadlines "
        f"{100 * out['missed_deadline_share']:.3f} %"
    )
    faulted = any(
        t["to"] in ("SAFE", "FALLBACK") and t["cause"] != out["stop_cause"]
        and not t["cause"].startswith("operator ")
        for t in out["transitions"]
    )
    if faulted:
        raise SystemExit(1)
