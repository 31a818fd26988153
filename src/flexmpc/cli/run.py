"""``flexmpc run``: the supervised real-time loop against a machine (OPC UA) or the twin."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from flexmpc.cli._machine import (
    DEFAULT_CLIENT,
    ClientOptions,
    TareOpt,
    client_options,
    open_machine,
)
from flexmpc.cli._options import (
    MAX_RUN_S,
    ControllerOpt,
    LevelOpt,
    ModelOpt,
    PlantOpt,
    ReferenceOpt,
    RetractOpt,
    RmseFromOpt,
    SeedOpt,
    UOpt,
    duration_opt,
    finite,
    switch_opt,
)
from flexmpc.cli.run_spec import RUN_DEFAULTS as _D
from flexmpc.cli.run_spec import RunSpec
from flexmpc.errors import InputError

HELP = """The supervised real-time loop against an OPC UA machine (or the twin).

One checked command per period; on faults hold, fallback and a ramp to the retract command; the retract command last on SIGINT/SIGTERM. After a reconnect the run stays disarmed until SIGUSR1 arms it.

--machine is opc.tcp://HOST:PORT (--cert/--key of this client, --server-cert to pin the server, --user with the password in $FLEXMPC_OPCUA_PASSWORD) or "twin" for the embedded twin on the wall clock. The loop delay is measured every period (the machine's AppliedCommandSeq); a model identified at another delay is refused before arming. The JSON has the keys of `flexmpc simulate` plus period_ms {p50, p99, max}, missed_deadline_share, loop_delay_periods, the transitions, the final state and the outcome.

Exit status: 0 held; 1 a fault (FALLBACK or SAFE) or the machine lost; 2 bad input or a model of another loop delay; 3 RMSE after engagement above --max-rmse-N; 4 the lift-off ended by its timeout.

Examples:

  flexmpc run --machine opc.tcp://127.0.0.1:4840 \\
      --cert pki/client_cert.der --key pki/client_key.pem \\
      --server-cert pki/server_cert.der --user operator \\
      --model model.npz --controller adaptive --duration-s 60 --json run.json

  flexmpc run --machine twin --controller constant --u-V 4.75 1.0 \\
      --duration-s 5 --log run.parquet
"""


def register(app: typer.Typer) -> None:
    @app.command("run", help=HELP)
    @client_options
    def run(
        machine: Annotated[str, typer.Option(help="opc.tcp://HOST:PORT or twin")],
        controller: ControllerOpt = _D.controller,
        model: ModelOpt = None,
        u_v: UOpt = None,
        fallback: Annotated[str, typer.Option(help="fallback controller, or none")] = _D.fallback,
        reference: ReferenceOpt = _D.reference,
        level_n: LevelOpt = _D.level_N,
        duration_s: duration_opt("run time, s (default: until Ctrl-C)", MAX_RUN_S) = None,
        retract_v: RetractOpt = _D.retract_V,
        hold_s: Annotated[
            float, typer.Option("--hold-s", help="time of bad periods (a stale or implausible "
                                "reading, a failed step) ridden through on the last good "
                                "command before fallback or safe state, s",
                                callback=finite("--hold-s", 0.0, 10.0, lo_open=True))
        ] = _D.hold_s,
        max_rmse_n: Annotated[
            float, typer.Option("--max-rmse-N", help="RMSE after engagement above which the "
                                "run exits with status 3, N",
                                callback=finite("--max-rmse-N", 0.0, 100.0, lo_open=True))
        ] = _D.max_rmse_N,
        max_rate: Annotated[
            float, typer.Option("--max-rate-V-per-s", help="command rate limit, V/s (at most 1e4)",
                                callback=finite("--max-rate-V-per-s", 0.0, 1e4, lo_open=True))
        ] = _D.max_rate_V_per_s,
        client: ClientOptions = DEFAULT_CLIENT,  # --cert ... --timeout-s (client_options)
        tare: TareOpt = None,
        engage: switch_opt("--engage/--no-engage",
                           "arm through touchdown and a bumpless hand-over; lift off at the end "
                           "(--no-engage: hand over at once, as in contact)") = _D.engage,
        handover_n: Annotated[
            float | None,
            typer.Option("--handover-N", help="force both ends are brought to before the "
                         "controller takes over, N (default: inside the model's force range, "
                         "or 1 N without a model)", callback=finite("--handover-N", 0.5, 100.0)),
        ] = _D.handover_N,
        fit_check: switch_opt("--fit-check/--no-fit-check",
                              "refuse a model whose one-step error on the first contact is far "
                              "above its identification accuracy") = _D.fit_check,
        scheduling: switch_opt("--scheduling/--no-scheduling",
                               "ask the OS for real-time scheduling where it grants it") = _D.scheduling,
        cpu: Annotated[
            int | None, typer.Option(help="pin the loop to this CPU, where the OS allows",
                                     min=0, max=4095)
        ] = _D.cpu,
        subscribe: switch_opt("--subscribe/--poll",
                              "receive the forces by an OPC UA subscription (its own timer: the "
                              "loop delay may vary) or poll them phase-locked to the machine's "
                              "measurement counter (a fixed delay)") = _D.subscribe,
        plant: PlantOpt = _D.plant,  # of --machine twin
        simulated_time: switch_opt("--simulated-time/--wall-clock",
                                   "--machine twin: step the twin in simulated time, as fast as "
                                   "it computes (the same supervised run, not real time)") = _D.simulated_time,
        seed: SeedOpt = _D.seed,
        settle_s: RmseFromOpt = _D.settle_s,
        json_out: Annotated[Path | None, typer.Option("--json", help="summary JSON")] = None,
        log: Annotated[Path | None, typer.Option(help="run log, .parquet (rotated)")] = None,
        hmi: Annotated[
            str | None,
            typer.Option(help="serve the operator's web page on [HOST:]PORT (127.0.0.1 unless "
                         "HOST); the run arms at its start as without the page (flexmpc hmi "
                         "--twin starts disarmed)"),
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
        execute(RunSpec(
            machine=machine, controller=controller, model=model, u_V=u_v, fallback=fallback,
            reference=reference, level_N=level_n, duration_s=duration_s, retract_V=retract_v,
            hold_s=hold_s, max_rmse_N=max_rmse_n, max_rate_V_per_s=max_rate, client=client,
            tare=tare, engage=engage, handover_N=handover_n, fit_check=fit_check,
            scheduling=scheduling, cpu=cpu, subscribe=subscribe, plant=plant,
            simulated_time=simulated_time, seed=seed, settle_s=settle_s, json_out=json_out,
            log=log, hmi_host=host, hmi_port=port, setpoint_range_N=setpoint_range_n,
            hmi_cert=hmi_cert, hmi_key=hmi_key, insecure_http=insecure_http,
        ))


def execute(spec: RunSpec) -> None:
    """``flexmpc run`` (and ``flexmpc hmi --twin``): check everything, connect once, build the
    controllers once, run, report; the JSON is written on every exit path after the checks."""
    import dataclasses

    from flexmpc._io import write_json

    # the same loaders as `flexmpc simulate` imports (a duplicated-code report pairs the two
    # import lists): imported here, not at the top, for the start-up time of the CLI
    from flexmpc.cli._common import (
        check_outputs,
        load_model,
        load_reference,
        make_twin,
        reachable_force_N,
        reference_file,
    )
    from flexmpc.control.registry import (
        CONTROLLER_NAMES,
        check_request,
        make_controller,
        model_loop_delay,
    )
    from flexmpc.runtime.checks import MeasurementLimits
    from flexmpc.runtime.delay_scheduled import DelayScheduled
    from flexmpc.runtime.engagement import EngagementConfig, default_handover_N
    from flexmpc.runtime.machine import MachineConnectionError, SimulatedMachine
    from flexmpc.runtime.model_fit import ModelFitCheck
    from flexmpc.runtime.outcome import EXIT_BAD_INPUT, run_outcome
    from flexmpc.runtime.runlog import check_new_run_log
    from flexmpc.runtime.runner import RunAborted
    from flexmpc.runtime.session import make_fallback, run_session
    from flexmpc.runtime.supervisor import SupervisorConfig
    from flexmpc.runtime.tare import Tare, TaredMachine
    from flexmpc.tuning.pid_tuner import (
        TUNED_CONTROLLERS,
        gains_for_loop_delay,
        pid_configs_for_loop,
    )

    machine, controller, model, u_v = spec.machine, spec.controller, spec.model, spec.u_V
    fallback, reference, plant, seed = spec.fallback, spec.reference, spec.plant, spec.seed
    client, tare, log, json_out = spec.client, spec.tare, spec.log, spec.json_out
    retract_v, duration_s, host = spec.retract_V, spec.duration_s, spec.hmi_host

    # every option and file is checked here, before anything connects
    check_outputs(
        {"--model": model, "--plant": plant, "--reference": reference_file(reference),
         **client.files,
         "--tare": tare},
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
    ref = load_reference(reference, spec.level_N, reach)
    net = load_model(model)
    hmi_options = None
    if host is not None:
        from flexmpc.hmi.options import HmiOptions, default_setpoint_range_N, model_info

        hmi_options = HmiOptions(
            host=host, port=spec.hmi_port,
            setpoint_range_N=spec.setpoint_range_N or default_setpoint_range_N(net),
            cert=spec.hmi_cert, key=spec.hmi_key, insecure_http=spec.insecure_http,
            info={"controller": controller, "fallback": fallback, "machine": machine,
                  "reference": reference, "model": model_info(model, net),
                  "retract_V": list(retract_v), "log": str(log) if log else None},
        )
    elif spec.setpoint_range_N is not None or spec.hmi_cert or spec.hmi_key \
            or spec.insecure_http:
        raise InputError("--setpoint-range-N, --hmi-cert, --hmi-key and --insecure-http need --hmi")
    # the twin's loop delay is known before connecting: its own I/O delay and one period
    twin_delay = None if twin is None else twin.params.loop_delay_periods
    # refused now, not after connecting (the controller is built once, connected)
    check_request(controller, model=net, u_V=u_v, loop_delay_periods=twin_delay)
    loop_delay = twin_delay if twin is not None else model_loop_delay(net)
    config = SupervisorConfig(
        measurement=limits, max_rate_V_per_s=spec.max_rate_V_per_s, retract_V=retract_v,
        hold_s=spec.hold_s,
    )
    if hmi_options is not None:  # the page's chart shows at least this band
        hmi_options.info["tracking_error_N"] = config.tracking_error_N
    if log is not None:
        check_new_run_log(log)
    tare_record = Tare.load(tare) if tare is not None else None
    if spec.simulated_time and twin is None:
        raise InputError("--simulated-time needs --machine twin (a machine runs in real time)")
    if twin is not None:
        # a run that waits for an arm starts with the roller lifted (the retract command)
        target = SimulatedMachine(twin, seed=seed, simulated_time=spec.simulated_time,
                                  start_V=None if spec.arm_at_start else retract_v)
    else:
        target = open_machine(machine, client, subscribe=spec.subscribe)
    if tare_record is not None:
        target = TaredMachine(target, tare_record)
    head = {"controller": controller, "reference": reference, "machine": machine,
            "pid_gains": gains_for_loop_delay(loop_delay) or "registry",
            "tare": None if tare_record is None else dataclasses.asdict(tare_record)}

    def fail(cause: str, status: int = 1) -> None:
        """Every exit path leaves the JSON: here the run could not start or go on."""
        typer.echo(f"flexmpc: run {'refused' if status == EXIT_BAD_INPUT else 'failed'}: "
                   f"{cause}", err=True)
        if json_out is not None:
            write_json(json_out, {**head, "final_state": "DISARMED", "stop_cause": cause,
                                  "aborted": True, "periods": 0, "transitions": [],
                                  "outcome": {"exit_status": status, "reason": cause}})
        raise SystemExit(status)

    try:
        target.connect()  # the machine's limits and period shape the controllers
    except MachineConnectionError as exc:
        target.close()
        fail(f"could not connect: {exc}")
    opts = {"input_limits_V": target.input_limits_V, "control_period_s": target.control_period_s}
    try:
        if duration_s is not None and duration_s < target.control_period_s:
            raise InputError(
                f"--duration-s {duration_s!r} is shorter than one control period of the "
                f"machine ({target.control_period_s} s)"
            )
        # a PID (the primary or the fallback) with the gains tuned for this loop's delay; where
        # it is known only once the run has measured it, the gains follow the measured delay
        def pid_for(name: str):
            return lambda d: make_controller(
                name, model=net, u_V=u_v,
                config=pid_configs_for_loop(loop_delay if d is None else d).get(name), **opts)

        def scheduled(name: str):
            return DelayScheduled(pid_for(name),
                                  label=lambda d: gains_for_loop_delay(d) or "registry")

        follows = loop_delay is None
        ctrl = (scheduled(controller) if follows and controller in TUNED_CONTROLLERS
                else pid_for(controller)(None))
        fb = (scheduled(fallback) if follows and fallback in TUNED_CONTROLLERS
              else make_fallback(fallback, net, config=pid_configs_for_loop(loop_delay).get(fallback),
                                 **opts))
    except BaseException:
        target.close()
        raise
    engagement = None
    if spec.engage:
        hand = spec.handover_N if spec.handover_N is not None else default_handover_N(net)
        engagement = EngagementConfig(handover_N=hand, liftoff_N=max(hand, 1.5))
    config = dataclasses.replace(config, engagement=engagement)
    check = (ModelFitCheck.for_model(net, target.control_period_s)
             if (net is not None and spec.fit_check and spec.engage) else None)
    try:
        summary = run_session(
            target, ctrl, ref, duration_s=duration_s, fallback=fb, config=config,
            log_path=log, announce=lambda line: typer.echo(line, err=True),
            settle_s=spec.settle_s, hmi=hmi_options, fit_check=check,
            scheduling=spec.scheduling, scheduling_cpu=spec.cpu,
            design_delay_periods=model_loop_delay(net) if net is not None else None,
            arm_at_start=spec.arm_at_start,
        )
    except (MachineConnectionError, RunAborted) as exc:
        fail(str(exc))
    out = {**head, **summary}
    for c in (ctrl, fb):  # the gains a PID drove with once the run had measured its delay
        if isinstance(c, DelayScheduled):
            out["pid_gains"] = c.settings_label
            break
    out["outcome"] = run_outcome(out, max_rmse_N=spec.max_rmse_N)
    if json_out is not None:
        write_json(json_out, out)
    pm = out["period_ms"]
    mean = out["mean_force_N"]
    typer.echo(
        f"final state {out['final_state']}; mean force {mean[0]} / {mean[1]} N; period p50 "
        f"{pm['p50']} ms, p99 {pm['p99']} ms, max {pm['max']} ms; missed deadlines "
        f"{100 * out['missed_deadline_share']:.3f} %"
    )
    delay = out["loop_delay_periods"]
    typer.echo(f"loop delay: design {delay['design_periods']} period(s) "
               f"({delay['design_source']}); periods by delay {delay['histogram']}", err=True)
    for w in out.get("warnings", []):
        typer.echo(f"warning at {w['time_s']:.2f} s: {w['message']}", err=True)
    status = out["outcome"]["exit_status"]
    if status:
        typer.echo(f"flexmpc: run exit status {status}: {out['outcome']['reason']}", err=True)
        raise SystemExit(status)
