"""One meaning for a plant specification (``flexmpc.plant.spec``), whatever takes it: a variant
name, a TOML file, a mapping over a variant, ``PlantParams`` or nothing."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flexmpc.errors import InputError
from flexmpc.experiments.config import quick_config
from flexmpc.experiments.plants import make_plant
from flexmpc.plant import PlantParams
from flexmpc.plant.params import PLANT_VARIANTS, plant_variant
from flexmpc.plant.spec import plant_mapping, plant_name, resolve_plant
from tests.conftest import examples

#: Parameters a user changes, with values inside their ranges.
_CHANGES = st.fixed_dictionaries({}, optional={
    "flexure_stiffness_N_per_mm": st.floats(5.0, 20.0),
    "stamp_modulus_MPa": st.floats(0.5, 3.0),
    "web_speed_mm_per_s": st.floats(0.5, 30.0),
    "command_delay_periods": st.integers(0, 3),
})


def test_every_form_of_a_variant_names_the_same_plant(tmp_path):
    for name in PLANT_VARIANTS:
        want = plant_variant(name)
        toml = tmp_path / f"{name}.toml"
        toml.write_text(f'variant = "{name}"\n[plant]\n')
        for spec in (name, {"variant": name}, toml, str(toml), want):
            assert resolve_plant(spec) == want, spec
    assert resolve_plant(None) == PlantParams() == resolve_plant({})


@settings(max_examples=examples(30), deadline=None)
@given(variant=st.sampled_from(PLANT_VARIANTS), changes=_CHANGES)
def test_a_mapping_and_its_toml_file_are_the_same_plant(tmp_path_factory, variant, changes):
    spec = {"variant": variant, **changes}
    params = resolve_plant(spec)
    for key, value in changes.items():
        assert getattr(params, key) == value
    toml = tmp_path_factory.mktemp("p") / "p.toml"
    toml.write_text(f'variant = "{variant}"\n[plant]\n'
                    + "".join(f"{k} = {v!r}\n" for k, v in changes.items()))
    assert resolve_plant(toml) == params
    # written back as a mapping (what the reproduction's tasks carry), the same plant again
    assert resolve_plant(plant_mapping(spec)) == params
    assert resolve_plant(plant_mapping(toml) or {}) == params


def test_bad_specifications_are_refused_naming_the_option(tmp_path):
    with pytest.raises(InputError, match=r"--plant 'nosuch' is neither a plant variant "
                                         r"\(fast, calibrated\) nor a \.toml file"):
        resolve_plant("nosuch", option="--plant")
    with pytest.raises(InputError, match="plant: plant file .* does not exist"):
        resolve_plant(tmp_path / "missing.toml")
    with pytest.raises(InputError, match="plant: .*'flexure_stiffness_N_per_mm'"):
        resolve_plant({"flexure_stiffness_N_per_mm": -1.0})
    with pytest.raises(InputError, match="plant: .*variant 'x'"):
        resolve_plant({"variant": "x"})
    with pytest.raises(InputError, match="plant must be a plant variant"):
        resolve_plant(3.0)  # type: ignore[arg-type]


def test_names_for_captions(tmp_path):
    assert plant_name(None) == "fast" and plant_name("calibrated") == "calibrated"
    assert plant_name(tmp_path / "my_press.toml") == "my_press"
    assert plant_name({"variant": "calibrated"}) == "calibrated"
    assert plant_name({"flexure_stiffness_N_per_mm": 12.0}) == "custom"


def test_the_experiments_the_gym_env_and_the_cli_read_a_plant_alike(tmp_path):
    from flexmpc.cli._common import load_plant_params
    from flexmpc.gym import FlexurePrinterEnv

    toml = tmp_path / "stiff.toml"
    toml.write_text('variant = "calibrated"\n[plant]\nflexure_stiffness_N_per_mm = 14.0\n')
    want = resolve_plant(toml)
    assert load_plant_params(toml) == want
    assert make_plant(plant_mapping(toml)).params == want
    env = FlexurePrinterEnv(plant="calibrated")
    assert env.params == plant_variant("calibrated")
    env = FlexurePrinterEnv(plant=toml)
    assert env.params == want
    # the reproduction on a file: its twin, named after the file
    cfg = quick_config(plant_variant="stiff", plant_params=want.to_dict())
    assert make_plant(cfg.plant()).params == want
    assert make_plant(cfg.plant({"web_speed_mm_per_s": 3.0})).params.web_speed_mm_per_s == 3.0
    with pytest.raises(InputError, match="plant_params"):
        quick_config(plant_variant="stiff", plant_params={"flexure_stiffness_N_per_mm": -2.0})
    np.testing.assert_equal(want.loop_delay_periods, plant_variant("calibrated").loop_delay_periods)


def test_reproduce_takes_a_plant_file(tmp_path, monkeypatch, capsys):
    import flexmpc.cli.reproduce
    from flexmpc.cli import main
    from flexmpc.tuning.pid_tuner import load_gains

    seen = {}

    class _Stop(Exception):
        pass

    def capture(config, workers, scheduler):
        seen["config"] = config
        raise _Stop

    monkeypatch.setattr(flexmpc.cli.reproduce, "_run_with_progress", capture)
    toml = tmp_path / "press_b.toml"
    toml.write_text('variant = "calibrated"\n[plant]\nweb_speed_mm_per_s = 2.0\n')
    with pytest.raises(_Stop):
        main(["reproduce", "--quick", "--plant", str(toml), "--out", str(tmp_path / "o")])
    cfg = seen["config"]
    assert cfg.plant_variant == "press_b"
    assert make_plant(cfg.plant()).params == resolve_plant(toml)
    # its PID gains are those tuned for its loop delay (the calibrated twin's: d = 2)
    assert cfg.pid_gains == load_gains("calibrated")
    bad = tmp_path / "bad.toml"
    bad.write_text("[plant]\nweb_speed_mm_per_s = -2.0\n")
    assert main(["reproduce", "--quick", "--plant", str(bad), "--out", str(tmp_path / "p")]) == 2
    assert "--plant: " in capsys.readouterr().err and not (tmp_path / "p").exists()
