"""`--set name=value` overrides and parameter validation."""

import pytest

from swarm.core.config import (
    M_SAFE_FILTERED_M,
    PlannerParams,
    WorldParams,
    apply_overrides,
    planner_params,
)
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


def test_the_sub_goal_margin_defaults_to_the_papers_without_the_filter_and_to_a_narrow_one_with_it():
    assert planner_params("off") == PlannerParams()
    assert PlannerParams().m_safe_m == 1.5  # ALGORITHM.md's, which swarm bench paper keeps
    with_filter = planner_params("cbf")
    assert with_filter.m_safe_m == M_SAFE_FILTERED_M < 1.5
    assert with_filter == PlannerParams(m_safe_m=M_SAFE_FILTERED_M)  # nothing else differs
    for safety in ("off", "cbf"):  # --set wins in either mode
        assert planner_params(safety, ["m_safe_m=0.8", "k_rep=300"]).m_safe_m == 0.8
    with pytest.raises(ConfigError, match="m_safe_m"):
        planner_params("cbf", ["m_safe_m=wide"])
    from swarm.runtime.evaluator import EvalOptions

    assert EvalOptions(safety="cbf").planner_params == with_filter  # the evaluator plans as swarm up does
    assert EvalOptions(safety="off").planner_params == PlannerParams()


def test_world_params_reject_non_positive_values():
    with pytest.raises(ConfigError, match="dt_s"):
        WorldParams(dt_s=0.0)
    assert apply_overrides(WorldParams(), ["cam_width_px=64"]).cam_width_px == 64


def test_render_workers_auto_is_one_per_usable_core_and_bad_values_name_the_fix():
    import os

    from swarm.cli.options import render_workers_of

    assert render_workers_of("auto") == max(1, min(8, len(os.sched_getaffinity(0))))
    assert render_workers_of("0") == 0 and render_workers_of("3") == 3
    for bad in ("9", "-1", "many"):
        with pytest.raises(ConfigError, match="choose auto"):
            render_workers_of(bad)
