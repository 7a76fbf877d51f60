"""`--set name=value` overrides and parameter validation."""

import pytest

from agents.params import PlannerParams
from swarm.core.config import WorldParams, apply_overrides
from swarm.core.errors import ConfigError


def test_overrides_convert_to_the_field_type():
    p = apply_overrides(PlannerParams(), ["k_rep=300", "k_nn=5"])
    assert p.k_rep == 300.0 and isinstance(p.k_rep, float)
    assert p.k_nn == 5 and isinstance(p.k_nn, int)
    assert PlannerParams().k_rep == 500.0  # the original is untouched


@pytest.mark.parametrize("item,needle", [
    ("k_rep", "name=value"),
    ("no_such=1", "no such parameter"),
    ("k_nn=three", "expected a int"),
    ("v_max_mps=-1", "must be > 0"),
])
def test_bad_overrides_name_the_problem(item, needle):
    with pytest.raises(ConfigError, match=needle):
        apply_overrides(PlannerParams(), [item])


def test_world_params_reject_non_positive_values():
    with pytest.raises(ConfigError, match="dt_s"):
        WorldParams(dt_s=0.0)
    assert apply_overrides(WorldParams(), ["cam_width_px=64"]).cam_width_px == 64


def test_render_workers_auto_is_one_per_usable_core_and_bad_values_name_the_fix():
    import os

    from swarm.cli import _workers

    assert _workers("auto") == max(1, min(8, len(os.sched_getaffinity(0))))
    assert _workers("0") == 0 and _workers("3") == 3
    for bad in ("9", "-1", "many"):
        with pytest.raises(ConfigError, match="choose auto"):
            _workers(bad)
