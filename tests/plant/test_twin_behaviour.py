"""The behaviours twin.md asks of the twin, each with the number it asserts."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from flexmpc.ident.excitation import PAPER_RANGES_V, pulse_train
from flexmpc.plant import FlexurePrinterTwin, PlantParams
from tests.conftest import settle

BOX_CORNERS = [(u1, u2) for u1 in PAPER_RANGES_V[0] for u2 in PAPER_RANGES_V[1]]


def test_nominal_command_gives_about_13_N_at_both_ends():
    twin = FlexurePrinterTwin(seed=0)
    twin.reset(seed=0)
    y = np.array([twin.step(np.array([4.75, 1.0])) for _ in range(500)])
    mean = y.mean(axis=0)
    assert np.all((mean > 12.0) & (mean < 14.0)), mean


@pytest.mark.parametrize("corner", BOX_CORNERS)
def test_identification_box_corners_stay_within_7_to_19_N(quiet_params, corner):
    force = settle(quiet_params, corner)
    assert np.all((force > 7.0) & (force < 19.0)), (corner, force)


def test_box_spans_the_paper_force_range(quiet_params):
    forces = np.array([settle(quiet_params, c) for c in BOX_CORNERS])
    # paper Fig. 6: about 8-18 N over the box
    assert forces.min() < 10.0 and forces.max() > 16.0


def test_step_settles_to_2_percent_within_0_3_s(quiet_params):
    twin = FlexurePrinterTwin(quiet_params)
    twin.reset(u0_V=(4.5, 1.0))
    before = twin.true_contact_force_N
    y = np.array([twin.step(np.array([5.0, 1.3])) for _ in range(150)])
    final = y[-1]
    for k in range(2):
        band = 0.02 * abs(final[k] - before[k])
        outside = np.where(np.abs(y[:, k] - final[k]) > band)[0]
        settle_s = (outside[-1] + 1) * twin.control_period_s if outside.size else 0.0
        assert settle_s < 0.3, (k, settle_s)
    assert np.all(np.abs(final - before) > 0.5)  # the step really moved both ends


def test_each_input_moves_both_forces_by_at_least_20_percent(quiet_params):
    f0 = settle(quiet_params, (4.75, 1.0))
    f1 = settle(quiet_params, (4.85, 1.0))
    f2 = settle(quiet_params, (4.75, 1.1))
    gain = np.column_stack([(f1 - f0) / 0.1, (f2 - f0) / 0.1])  # N/V, columns = inputs
    assert gain[1, 0] >= 0.2 * gain[0, 0], gain
    assert gain[0, 1] >= 0.2 * gain[1, 1], gain


def test_static_map_is_nonlinear(quiet_params):
    g1 = np.linspace(*PAPER_RANGES_V[0], 5)
    g2 = np.linspace(*PAPER_RANGES_V[1], 5)
    u = np.array([(a, b) for a in g1 for b in g2])
    f = np.array([settle(quiet_params, x, n=5) for x in u])
    design = np.column_stack([u, np.ones(len(u))])
    coef, *_ = np.linalg.lstsq(design, f, rcond=None)
    deviation = np.abs(f - design @ coef).max()
    # inside the box the best affine map misses by more than twice the load-cell noise (0.015 N)
    assert deviation > 0.03, deviation
    # and at low force the contact lifts off: the map saturates at zero
    low = settle(quiet_params, (1.0, -1.5), n=5)
    assert np.all(low < 1.0), low
    twin = FlexurePrinterTwin(quiet_params)
    twin.reset(u0_V=(1.0, -1.5))
    assert np.any(twin.pressure_profile_MPa() == 0.0)


def _ripple_period_s(speed_mm_per_s: float) -> float:
    p = PlantParams(
        web_speed_mm_per_s=speed_mm_per_s, loadcell_noise_N=0.0, loadcell_resolution_N=0.0,
        runout_2x_ratio=0.0, impression_runout_um=0.0, tension_sensor_noise_N=0.0,
        rewind_torque_noise_N_m=0.0, rewind_eccentricity_um=0.0, temperature_drift_K_per_h=0.0,
    )
    twin = FlexurePrinterTwin(p, seed=2)
    twin.reset(seed=2)
    n = 4000
    y = np.array([twin.step(np.array([4.75, 1.0]))[0] for _ in range(n)])
    spectrum = np.abs(np.fft.rfft(y - y.mean()))
    freqs = np.fft.rfftfreq(n, twin.control_period_s)
    return 1.0 / freqs[np.argmax(spectrum[1:]) + 1]


def test_runout_period_follows_web_speed():
    radius_mm = PlantParams().print_roller_radius_mm
    for speed in (8.48, 16.96):
        expected = 2 * np.pi * radius_mm / speed  # one print-roller revolution: 20 s, 10 s
        assert _ripple_period_s(speed) == pytest.approx(expected, rel=0.1)


def test_runout_ripple_at_1_mm_per_s_is_0_1_to_0_5_N():
    twin = FlexurePrinterTwin(PlantParams(loadcell_noise_N=0.0, loadcell_resolution_N=0.0))
    twin.reset(seed=0)
    n = 17000  # one revolution at 1 mm/s
    y = np.array([twin.step(np.array([4.75, 1.0])) for _ in range(n)])
    kernel = np.ones(100) / 100  # 1 s means: the runout, not the tension noise
    smooth = np.array([np.convolve(y[:, k], kernel, mode="valid") for k in range(2)])
    p2p = np.ptp(smooth, axis=1)
    assert np.all((p2p > 0.1) & (p2p < 0.5)), p2p


def test_same_seed_bit_identical_different_seed_differs():
    u = pulse_train(200, seed=1)

    def run(seed):
        twin = FlexurePrinterTwin(seed=seed)
        twin.reset(seed=seed)
        return np.array([twin.step(x) for x in u])

    a, b, c = run(5), run(5), run(6)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_integration_error_against_4x_finer_substep(quiet_params):
    u = pulse_train(300, seed=3)

    def run(substeps):
        twin = FlexurePrinterTwin(dataclasses.replace(quiet_params, substeps_per_period=substeps))
        twin.reset(u0_V=u[0])
        return np.array([twin.step(x) for x in u])

    err = np.abs(run(20) - run(80)).max()
    assert err < 0.005, err  # a third of the load-cell noise; measured 1.3e-3 N


def test_numba_kernel_equals_numpy_reference():
    u = pulse_train(150, seed=4)
    out = []
    for backend in ("numba", "numpy"):
        twin = FlexurePrinterTwin(seed=9, backend=backend)
        twin.reset(seed=9)
        ys = np.array([twin.step(x) for x in u])
        out.append((ys, twin.true_contact_force_N, twin.state.displacement_mm))
    assert np.abs(out[0][0] - out[1][0]).max() <= 1e-9
    assert np.abs(out[0][1] - out[1][1]).max() <= 1e-9
    assert np.abs(out[0][2] - out[1][2]).max() <= 1e-9


def test_starts_at_static_equilibrium_not_an_impact(quiet_params):
    twin = FlexurePrinterTwin(quiet_params)
    y0 = twin.reset(u0_V=(5.0, 1.2))
    y = np.array([twin.step(np.array([5.0, 1.2])) for _ in range(20)])
    assert np.abs(y - y0).max() < 0.01


def test_bad_command_refused_state_unchanged():
    twin = FlexurePrinterTwin(seed=1)
    twin.reset(seed=1)
    twin.step(np.array([4.7, 1.0]))
    before = twin.state
    for bad in (np.array([np.nan, 1.0]), np.array([np.inf, 1.0]), np.zeros(3), "volts"):
        with pytest.raises(ValueError, match="u"):
            twin.step(bad)
    after = twin.state
    assert after.time_s == before.time_s
    assert np.array_equal(after.displacement_mm, before.displacement_mm)


def test_commands_clipped_to_amplifier_range(quiet_params):
    a = FlexurePrinterTwin(quiet_params)
    b = FlexurePrinterTwin(quiet_params)
    a.reset()
    b.reset()
    ya = a.step(np.array([100.0, 1.0]))
    yb = b.step(np.array([quiet_params.command_max_V[0], 1.0]))
    assert np.array_equal(ya, yb)


def test_leaving_the_flexure_range_is_reported():
    p = PlantParams(disturbances=False, misalignment_mm=(2.9, 2.9))
    twin = FlexurePrinterTwin(p)
    twin.reset(u0_V=(0.0, 0.0))
    assert twin.faults == ()
    for _ in range(50):
        twin.step(np.array([7.0, 4.0]))
    assert "stroke_limit" in twin.faults
    assert np.all(np.abs(twin.state.displacement_mm) < 3.5)  # the hard stop holds it
    twin.reset(u0_V=(0.0, 0.0))
    assert twin.faults == ()


def test_pressure_profile_in_film_range_and_follows_imbalance(quiet_params):
    twin = FlexurePrinterTwin(quiet_params)
    twin.reset(u0_V=(4.75, 1.0))
    p = twin.pressure_profile_MPa()
    assert p.shape == (quiet_params.n_strips,)
    assert np.all((p > 0.05) & (p < 0.2)), p
    twin.reset(u0_V=(5.3, 0.6))  # inner pushed harder than outer
    f = twin.true_contact_force_N
    p = twin.pressure_profile_MPa()
    assert f[0] > f[1] and p[0] > p[-1]


def test_temperature_drift_shifts_the_reading():
    base = dict(loadcell_noise_N=0.0, loadcell_resolution_N=0.0, runout_um=0.0,
                impression_runout_um=0.0, tension_sensor_noise_N=0.0,
                rewind_torque_noise_N_m=0.0, rewind_eccentricity_um=0.0,
                loadcell_zero_drift_N_per_K=(0.0, 0.0))
    cold = FlexurePrinterTwin(PlantParams(**base))
    warm = FlexurePrinterTwin(PlantParams(initial_temperature_offset_K=10.0, **base))
    for twin in (cold, warm):
        twin.reset(u0_V=(4.75, 1.0))
    for _ in range(20):
        yc = cold.step(np.array([4.75, 1.0]))
        yw = warm.step(np.array([4.75, 1.0]))
    # 10 K warmer: the magnets lose 1 % of their force (inner 28 N, outer 6 N actuator force)
    assert yw[0] < yc[0] - 0.1 and yw[1] < yc[1], yw - yc
    drifting = FlexurePrinterTwin(PlantParams(temperature_drift_K_per_h=18.0, **base))
    drifting.reset()
    for _ in range(1000):
        drifting.step(np.array([4.75, 1.0]))
    assert drifting.state.temperature_offset_K == pytest.approx(18.0 * 10.0 / 3600.0, rel=1e-6)
