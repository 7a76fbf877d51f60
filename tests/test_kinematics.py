import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm.core.config import WorldParams
from world.kinematics import Kin, step_kinematics, wrap_angle

P = WorldParams()  # dt 0.1 s, v_max 2 m/s, a_max 4 m/s^2, yaw rate 3 rad/s


def rest(yaw: float = 0.0) -> Kin:
    return Kin((0.0, 0.0), (0.0, 0.0), yaw)


def test_acceleration_is_clipped_as_a_vector():
    k = step_kinematics(rest(), (3.0, 4.0), P)  # |cmd| = 5, a_max * dt = 0.4
    assert k.vel_xy == pytest.approx((0.24, 0.32), abs=1e-15)
    assert math.hypot(*k.vel_xy) == pytest.approx(0.4, abs=1e-15)


def test_small_change_is_taken_exactly():
    k = step_kinematics(Kin((1.0, 2.0), (1.0, 0.0), 0.0), (1.2, 0.1), P)
    assert k.vel_xy == pytest.approx((1.2, 0.1), abs=1e-15)


def test_position_integrates_the_new_velocity():
    k = step_kinematics(Kin((1.0, 2.0), (1.0, 0.0), 0.0), (1.2, 0.1), P)
    assert k.pos_xy == pytest.approx((1.0 + 0.12, 2.0 + 0.01), abs=1e-15)


def test_speed_is_capped():
    fast = WorldParams(a_max_mps2=1000.0)
    k = step_kinematics(rest(), (30.0, 40.0), fast)
    assert k.vel_xy == pytest.approx((1.2, 1.6), abs=1e-12)
    k = rest()
    for _ in range(50):
        k = step_kinematics(k, (10.0, 0.0), P)
        assert math.hypot(*k.vel_xy) <= P.v_max_mps + 1e-12
    assert k.vel_xy == pytest.approx((2.0, 0.0))


def test_zero_command_brakes_at_a_max():
    k = Kin((0.0, 0.0), (2.0, 0.0), 0.0)
    speeds = []
    for _ in range(6):
        k = step_kinematics(k, (0.0, 0.0), P)
        speeds.append(k.vel_xy[0])
    assert speeds == pytest.approx([1.6, 1.2, 0.8, 0.4, 0.0, 0.0], abs=1e-12)


def test_yaw_rate_is_limited():
    k = Kin((0.0, 0.0), (0.0, 1.0), 0.0)  # heading +x, flying +y
    yaws = []
    for _ in range(7):
        k = step_kinematics(k, (0.0, 1.0), P)
        yaws.append(k.yaw_rad)
    assert yaws[:5] == pytest.approx([0.3, 0.6, 0.9, 1.2, 1.5], abs=1e-12)
    assert yaws[5] == pytest.approx(math.pi / 2, abs=1e-12)
    assert yaws[6] == pytest.approx(math.pi / 2, abs=1e-12)


def test_yaw_turns_the_short_way_across_pi_and_stays_wrapped():
    k = Kin((0.0, 0.0), (-1.0, -0.2), 3.0)  # target heading atan2(-0.2, -1) ~ -2.94
    k2 = step_kinematics(k, (-1.0, -0.2), P)
    target = math.atan2(-0.2, -1.0)
    expected_err = (target - 3.0) % (2 * math.pi)  # ~0.34 rad counter-clockwise
    assert expected_err < math.pi
    assert k2.yaw_rad == pytest.approx(wrap_angle(3.0 + 0.3), abs=1e-12)
    assert -math.pi < k2.yaw_rad <= math.pi
    k3 = step_kinematics(k2, (-1.0, -0.2), P)
    assert k3.yaw_rad == pytest.approx(target, abs=1e-12)


def test_heading_is_kept_when_hovering():
    k = step_kinematics(Kin((0.0, 0.0), (0.0, 0.0), 1.0), (0.0, 0.0005), P)
    assert k.yaw_rad == 1.0


def test_wrap_angle_range():
    assert wrap_angle(-math.pi) == math.pi
    assert wrap_angle(math.pi) == math.pi
    assert wrap_angle(3 * math.pi) == pytest.approx(math.pi)
    assert wrap_angle(-0.5) == -0.5
    assert wrap_angle(2 * math.pi + 0.25) == pytest.approx(0.25)


def test_non_finite_command_is_rejected():
    with pytest.raises(ValueError, match="not finite"):
        step_kinematics(rest(), (float("nan"), 0.0), P)


finite = st.floats(-20.0, 20.0, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(vx=finite, vy=finite, cx=finite, cy=finite, yaw=st.floats(-math.pi, math.pi))
def test_limits_hold_for_any_command(vx, vy, cx, cy, yaw):
    s = math.hypot(vx, vy)
    if s > P.v_max_mps:
        vx, vy = vx * P.v_max_mps / s, vy * P.v_max_mps / s
    k0 = Kin((1.0, -1.0), (vx, vy), wrap_angle(yaw))
    k1 = step_kinematics(k0, (cx, cy), P)
    dv = math.hypot(k1.vel_xy[0] - vx, k1.vel_xy[1] - vy)
    assert dv <= P.a_max_mps2 * P.dt_s + 1e-9
    assert math.hypot(*k1.vel_xy) <= P.v_max_mps + 1e-9
    assert abs(wrap_angle(k1.yaw_rad - k0.yaw_rad)) <= P.yaw_rate_max_rps * P.dt_s + 1e-9
    assert -math.pi < k1.yaw_rad <= math.pi
    assert k1.pos_xy[0] == 1.0 + k1.vel_xy[0] * P.dt_s
    assert k1 == step_kinematics(k0, (cx, cy), P)
