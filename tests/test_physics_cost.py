"""experiments.physics_cost: a contact pair's share of the physics step's operation count."""

import pytest

from dhal_jax.envs.config import EnvConfig
from dhal_jax.experiments import physics_cost


def test_a_pair_left_out_takes_its_rows_and_operations():
    result = physics_cost.pair_costs(EnvConfig(solver_ls_iterations=4), ["trunk-floor"])
    full, trunk = result["full"], result["pairs"]["trunk-floor"]
    assert full["constraint_rows"] == 74 and full["contacts"] == 15       # the flat scene (docs/benchmarks.md)
    assert trunk["constraint_rows"] == 8                                   # capsule-plane: 2 contacts x 4 edges
    assert 0.0 < trunk["step_share_flop"] < 0.5 and 0.0 < trunk["step_share_bytes"] < 0.5
    assert 0.0 < full["collision"]["mflop"] < full["step"]["mflop"]


def test_pair_names_list_the_scene_pairs():
    names = physics_cost.pair_names(EnvConfig())
    assert "trunk-floor" in names and "FR_calf-deck" in names and len(names) == len(set(names))


@pytest.mark.parametrize("argv, message", [
    (["--pairs", "moon"], "has no contact pair moon"),
    (["--pairs", ","], "(none given)"),
    (["--scene", "moon"], "unknown scene 'moon'"),
    (["env.bogus=1"], "unknown key"),
])
def test_bad_input_is_one_line(argv, message, capsys):
    assert physics_cost.main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err
