"""PlantParams: defaults, TOML reading and its refusals."""

from __future__ import annotations

import dataclasses

import pytest

from flexmpc.plant import PUBLIC_KEYS, PlantParams, PlantParamsError


def test_public_keys_and_defaults():
    p = PlantParams()
    for key in PUBLIC_KEYS:
        assert hasattr(p, key)
    assert p.web_speed_mm_per_s == 1.0
    assert p.web_tension_N == 20.0
    assert p.flexure_stiffness_N_per_mm == 10.0
    assert p.stamp_modulus_MPa == 1.5
    assert p.runout_um == 10.0
    assert p.loadcell_noise_N == 0.015
    assert p.loadcell_resolution_N == 0.03
    assert p.temperature_drift_K_per_h == 1.0
    assert p.disturbances is True
    assert len(p.misalignment_mm) == 2


def test_frozen_and_replace():
    p = PlantParams()
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.web_speed_mm_per_s = 2.0  # type: ignore[misc]
    q = dataclasses.replace(p, web_speed_mm_per_s=5.0)
    assert q.web_speed_mm_per_s == 5.0 and p.web_speed_mm_per_s == 1.0


def test_from_toml_reads_values(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text(
        "[plant]\nweb_speed_mm_per_s = 5\nmisalignment_mm = [1.2, -0.7]\ndisturbances = false\n"
    )
    p = PlantParams.from_toml(f)
    assert p.web_speed_mm_per_s == 5.0 and isinstance(p.web_speed_mm_per_s, float)
    assert p.misalignment_mm == (1.2, -0.7)
    assert p.disturbances is False


def test_toml_round_trip(tmp_path):
    p = dataclasses.replace(PlantParams(), runout_um=3.0, n_strips=12)
    f = tmp_path / "p.toml"
    f.write_text(p.to_toml())
    assert PlantParams.from_toml(f) == p


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("[plant]\nweb_sped_mm_per_s = 1.0\n", "web_sped_mm_per_s"),
        ("[plant]\nweb_speed_mm_per_s = 'fast'\n", "web_speed_mm_per_s"),
        ("[plant]\nweb_speed_mm_per_s = -1.0\n", "web_speed_mm_per_s"),
        ("[plant]\nstamp_modulus_MPa = 1e9\n", "stamp_modulus_MPa"),
        ("[plant]\ndisturbances = 1\n", "disturbances"),
        ("[plant]\nmisalignment_mm = [1.0]\n", "misalignment_mm"),
        ("[plant]\nmisalignment_mm = [1.0, 5.0]\n", "misalignment_mm"),
        ("[plant]\nn_strips = 2.5\n", "n_strips"),
        ("[plant]\nloadcell_noise_N = true\n", "loadcell_noise_N"),
        ("[plantt]\nweb_speed_mm_per_s = 1.0\n", "plantt"),
        ("[plant]\nweb_speed_mm_per_s = \n", "not valid TOML"),
    ],
)
def test_from_toml_refuses_bad_files(tmp_path, text, needle):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(PlantParamsError, match=needle):
        PlantParams.from_toml(f)


def test_missing_file(tmp_path):
    with pytest.raises(PlantParamsError, match="does not exist"):
        PlantParams.from_toml(tmp_path / "nope.toml")


def test_inconsistent_values_refused():
    with pytest.raises(PlantParamsError, match="command_min_V"):
        PlantParams(command_min_V=(5.0, 0.0), command_max_V=(4.0, 1.0))
    with pytest.raises(PlantParamsError, match="contact_width_mm"):
        PlantParams(contact_width_mm=150.0)
