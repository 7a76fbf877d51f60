import math

import numpy as np
import pytest

from swarm.core import scenario as scenarios
from swarm.core.config import WorldParams
from swarm.core.messages import SEG_OBSTACLE_BASE
from swarm.core.scenario import Obstacle, Scenario
from world.kinematics import Kin
from world.sim import CAM_FORWARD_OFFSET_M, WorldSim

P = WorldParams()
R = P.r_uav_m
ALT = 3.0
EYE = R + CAM_FORWARD_OFFSET_M  # camera ahead of the UAV centre [m]


def world(obstacles=(), starts=((0.0, 0.0),), targets=None, params=P, altitude=ALT) -> WorldSim:
    targets = targets or tuple((x + 50.0, y) for x, y in starts)
    sc = Scenario("test", altitude, tuple(starts), tuple(targets), tuple(obstacles), 4.0, "test")
    return WorldSim(sc, params)


def cylinder(x, y, radius, height=8.0) -> Obstacle:
    return Obstacle("cylinder", x, y, height, radius_m=radius)


def box(x, y, size, yaw=0.0) -> Obstacle:
    return Obstacle("box", x, y, size[2], size_m=tuple(size), yaw_rad=yaw)


def back_project(frame, mask=None):
    """World points (N x 3) of the pixels with depth (and `mask`), from the frame's intrinsics."""
    v, u = np.nonzero((frame.depth_mm > 0) & (True if mask is None else mask))
    z = frame.depth_mm[v, u] / 1000.0
    x_right = (u - frame.cx_px) / frame.fx_px * z
    y_down = (v - frame.cy_px) / frame.fy_px * z
    c, s = math.cos(frame.cam_yaw_rad), math.sin(frame.cam_yaw_rad)
    ex, ey, ez = frame.cam_pos_world
    # camera forward = (c, s, 0), right = (s, -c, 0), down = (0, 0, -1)
    return np.stack([ex + z * c + x_right * s, ey + z * s - x_right * c, ez - y_down], axis=1)


# -- camera ------------------------------------------------------------------------------------

def test_intrinsics_for_square_90_degree_camera():
    with world() as w:
        f = w.render(0)
    assert f.depth_mm.shape == f.seg.shape == (128, 128)
    assert f.depth_mm.dtype == np.uint16 and f.seg.dtype == np.uint16
    assert f.fx_px == pytest.approx(64.0) and f.fy_px == pytest.approx(64.0)
    assert (f.cx_px, f.cy_px) == (64.0, 63.0)
    assert (f.near_m, f.far_m) == (P.cam_near_m, P.cam_far_m)
    assert f.cam_pos_world == pytest.approx((EYE, 0.0, ALT))
    assert not f.depth_mm.flags.writeable


def test_centre_pixel_depth_of_a_wall():
    # wall face at x = EYE + 5: 5 m in front of the camera
    with world([box(EYE + 5.5, 0.0, (1.0, 4.0, 8.0))]) as w:
        f = w.render(0)
    centre = int(f.depth_mm[int(f.cy_px), int(f.cx_px)])
    assert abs(centre - 5000) <= 10
    wall = f.seg == SEG_OBSTACLE_BASE
    assert np.all(np.abs(f.depth_mm[wall].astype(int) - 5000) <= 10)


def test_wall_edges_land_on_the_predicted_pixels_at_sub_pixel_offsets():
    """The wall's left edge (y = +2) and top edge (z = 5) move through the image as the UAV
    moves; the first covered column and row must be where the intrinsics put the edge."""
    wall_x, half_w, top = EYE + 5.5, 2.0, 5.0
    with world([box(wall_x, 0.0, (1.0, 2 * half_w, top))]) as w:
        checked = 0
        for dy in np.linspace(0.0, 0.08, 9):
            for dx in np.linspace(0.0, 0.3, 4):
                w.set_kin(0, Kin((dx, dy), (0.0, 0.0), 0.0))
                f = w.render(0)
                z = wall_x - 0.5 - (dx + EYE)
                u_edge = f.cx_px - f.fx_px * (half_w - dy) / z
                v_edge = f.cy_px - f.fy_px * (top - ALT) / z
                row = f.seg[int(f.cy_px)] == SEG_OBSTACLE_BASE
                col = f.seg[:, int(f.cx_px)] == SEG_OBSTACLE_BASE
                for edge, covered in ((u_edge, row), (v_edge, col)):
                    if 0.05 < edge % 1.0 < 0.95:  # away from ties
                        assert int(np.argmax(covered)) == math.ceil(edge)
                        checked += 1
        assert checked > 40


def test_back_projected_points_lie_on_ground_cylinder_and_yawed_box():
    obstacles = [cylinder(6.5, 1.0, 1.5), box(7.0, -3.0, (2.0, 1.5, 6.0), yaw=0.6)]
    with world(obstacles) as w:
        f = w.render(0)
    near = f.depth_mm <= 8000
    ground = back_project(f, (f.seg == 0) & near)
    assert len(ground) > 2000
    assert np.abs(ground[:, 2]).max() < 0.02

    cyl = back_project(f, f.seg == SEG_OBSTACLE_BASE)
    assert len(cyl) > 300
    radial = np.hypot(cyl[:, 0] - 6.5, cyl[:, 1] - 1.0)
    assert np.abs(radial - 1.5).max() < 0.02
    assert cyl[:, 2].min() > -0.02

    pts = back_project(f, f.seg == SEG_OBSTACLE_BASE + 1)
    assert len(pts) > 200
    c, s = math.cos(0.6), math.sin(0.6)
    lx = c * (pts[:, 0] - 7.0) + s * (pts[:, 1] + 3.0)
    ly = -s * (pts[:, 0] - 7.0) + c * (pts[:, 1] + 3.0)
    lz = pts[:, 2] - 3.0
    outside = np.stack([np.abs(lx) - 1.0, np.abs(ly) - 0.75, np.abs(lz) - 3.0], axis=1).max(axis=1)
    assert np.abs(outside).max() < 0.02  # every point on the box surface


def test_analytic_ground_matches_the_rasterised_ground():
    sc = scenarios.load("paper")
    poses = [(0.0, 0.0, 0.0), (9.0, 1.2, 0.0), (10.0, -2.0, 0.3), (20.0, 0.0, math.pi / 2)]
    with WorldSim(sc, P) as fast, WorldSim(sc, P, raster_ground=True) as ref:
        for x, y, yaw in poses:
            for w in (fast, ref):
                w.set_kin(0, Kin((x, y), (0.0, 0.0), yaw))
            a, b = fast.render(0), ref.render(0)
            assert (a.seg != b.seg).sum() <= 3  # z-fighting where an obstacle meets the ground
            same = a.seg == b.seg
            diff = np.abs(a.depth_mm.astype(int) - b.depth_mm.astype(int))[same]
            assert diff.max() <= 2
            assert np.count_nonzero(a.depth_mm[a.seg == 0]) > 3000


def test_camera_follows_heading():
    # a cylinder north of the UAV: seen when facing +y, not when facing +x
    with world([cylinder(0.0, 6.0, 1.0)]) as w:
        assert not np.any(w.render(0).seg == SEG_OBSTACLE_BASE)
        w.set_kin(0, Kin((0.0, 0.0), (0.0, 0.0), math.pi / 2))
        f = w.render(0)
        assert f.cam_pos_world == pytest.approx((0.0, EYE, ALT))
        pts = back_project(f, f.seg == SEG_OBSTACLE_BASE)
        assert np.abs(np.hypot(pts[:, 0], pts[:, 1] - 6.0) - 1.0).max() < 0.02


def test_nothing_hit_and_beyond_far_is_zero():
    far_wall = box(EYE + P.cam_far_m + 5.0, 0.0, (1.0, 200.0, 50.0))
    with world([far_wall]) as w:
        f = w.render(0)
    assert not np.any(f.seg == SEG_OBSTACLE_BASE)
    top = slice(0, int(f.cy_px) - 2)
    assert np.all(f.depth_mm[top] == 0) and np.all(f.seg[top] == 0)
    assert f.depth_mm.max() <= P.cam_far_m * 1000
    assert np.all(f.depth_mm[-1] > 0)  # ground just below the camera


def test_segmentation_labels():
    obstacles = [cylinder(10.0, -3.0, 1.0), box(10.0, 3.0, (1.0, 1.0, 8.0))]
    starts = ((0.0, 0.0), (-20.0, 40.0), (4.0, 1.0))  # UAV 1 out of view
    with world(obstacles, starts=starts) as w:
        f = w.render(0)
        labels = set(np.unique(f.seg).tolist())
        assert labels == {0, 1 + 2, SEG_OBSTACLE_BASE, SEG_OBSTACLE_BASE + 1}  # never itself (1)
        uav2 = back_project(f, f.seg == 1 + 2)
        assert len(uav2) > 20
        dist = np.linalg.norm(uav2 - np.array([4.0, 1.0, ALT]), axis=1)
        assert np.abs(dist - R).max() < 0.03  # the renderer's sphere is a coarse polyhedron
        # UAV 2 looking back (-x) sees UAV 0 and nothing of the obstacles
        w.set_kin(2, Kin((4.0, 1.0), (0.0, 0.0), math.pi))
        assert set(np.unique(w.render(2).seg).tolist()) == {0, 1 + 0}


def test_rgb_only_when_asked():
    with world() as w:
        assert w.render(0).rgb is None
        rgb = w.render(0, with_rgb=True).rgb
    assert rgb.shape == (128, 128, 3) and rgb.dtype == np.uint8


def test_non_square_camera_keeps_square_pixels():
    params = WorldParams(cam_width_px=160, cam_height_px=96)
    with world([box(EYE + 5.5, 0.0, (1.0, 4.0, 8.0))], params=params) as w:
        f = w.render(0)
    assert f.depth_mm.shape == (96, 160)
    assert f.fx_px == pytest.approx(f.fy_px) and f.fy_px == pytest.approx(48.0)
    assert (f.cx_px, f.cy_px) == (80.0, 47.0)
    ground = back_project(f, (f.seg == 0) & (f.depth_mm <= 8000))
    assert np.abs(ground[:, 2]).max() < 0.02
    wall = back_project(f, f.seg == SEG_OBSTACLE_BASE)
    assert np.abs(wall[:, 1]).max() < 2.0 + 0.08


# -- collisions --------------------------------------------------------------------------------

def place(w, uav_id, x, y):
    w.set_kin(uav_id, Kin((x, y), (0.0, 0.0), 0.0))


def test_cylinder_contact_counts_once_at_onset():
    with world([cylinder(5.0, 0.0, 1.0)]) as w:
        hold = frozenset({0})
        place(w, 0, 5.0 - 1.0 - R - 0.01, 0.0)  # 1 cm clear
        r = w.step({}, held=hold)
        assert r.new_collisions == ()
        assert r.min_clearance_m == pytest.approx(R + 0.01, abs=1e-6)
        place(w, 0, 5.0 - 1.0 - R + 0.01, 0.0)  # 1 cm into it
        r = w.step({}, held=hold)
        assert r.new_collisions == (("obstacle", 0, 0),)
        assert r.min_clearance_m == pytest.approx(R - 0.01, abs=1e-6)
        assert w.step({}, held=hold).new_collisions == ()  # persists: not counted again
        place(w, 0, 0.0, 0.0)
        assert w.step({}, held=hold).new_collisions == ()
        assert w.active_contacts == frozenset()
        place(w, 0, 5.0 - 1.0 - R + 0.01, 0.0)
        assert w.step({}, held=hold).new_collisions == (("obstacle", 0, 0),)


def test_flying_through_a_cylinder_is_one_collision():
    with world([cylinder(6.0, 0.0, 1.0)]) as w:
        events = []
        for _ in range(60):
            events += w.step({0: (2.0, 0.0)}).new_collisions
        assert w.kin(0).pos_xy[0] > 8.0
    assert events == [("obstacle", 0, 0)]


def test_yawed_box_contact_along_its_face_normal():
    yaw = 0.7
    n = (math.cos(yaw), math.sin(yaw))  # the box's local +x face normal
    with world([box(0.0, 10.0, (2.0, 4.0, 8.0), yaw=yaw)], starts=((0.0, 0.0),)) as w:
        for gap, hit in ((0.02, False), (-0.02, True)):
            d = 1.0 + R + gap
            place(w, 0, d * n[0], 10.0 + d * n[1])
            r = w.step({}, held=frozenset({0}))
            assert r.new_collisions == ((("obstacle", 0, 0),) if hit else ())
            assert r.min_clearance_m == pytest.approx(R + gap, abs=1e-4)


def test_uav_uav_contact_and_separation():
    with world(starts=((0.0, 0.0), (10.0, 0.0), (20.0, 0.0))) as w:
        hold = frozenset(w.uav_ids)
        place(w, 1, 2 * R + 0.01, 0.0)
        r = w.step({}, held=hold)
        assert r.new_collisions == ()
        assert r.min_separation_m == pytest.approx(2 * R + 0.01)
        place(w, 2, 0.0, 2 * R - 0.01)
        r = w.step({}, held=hold)
        assert r.new_collisions == (("uav", 0, 2),)
        assert r.min_separation_m == pytest.approx(2 * R - 0.01)
        assert w.step({}, held=hold).new_collisions == ()


def test_single_uav_and_far_obstacles_give_inf():
    with world([cylinder(40.0, 0.0, 1.0)]) as w:
        r = w.step({})
    assert r.min_separation_m == math.inf and r.min_clearance_m == math.inf
    assert r.new_collisions == () and r.arrived == ()


def test_reset_contacts_after_resume():
    with world([cylinder(5.0, 0.0, 1.0)]) as w:
        place(w, 0, 4.0, 0.0)
        w.reset_contacts()
        assert w.active_contacts == frozenset({("obstacle", 0, 0)})
        assert w.step({}, held=frozenset({0})).new_collisions == ()


# -- stepping ----------------------------------------------------------------------------------

def test_held_uavs_keep_pose_and_uncommanded_uavs_brake():
    with world(starts=((0.0, 0.0), (0.0, 5.0))) as w:
        for _ in range(5):
            w.step({0: (2.0, 0.0), 1: (2.0, 0.0)})
        held_before = w.kin(1)
        w.step({1: (2.0, 0.0)}, held=frozenset({1}))
        assert w.kin(1).pos_xy == held_before.pos_xy and w.kin(1).vel_xy == (0.0, 0.0)
        assert w.kin(1).yaw_rad == held_before.yaw_rad
        assert w.kin(0).vel_xy == pytest.approx((2.0 - 0.4, 0.0))  # no command: braking
        with pytest.raises(KeyError):
            w.step({7: (0.0, 0.0)})


def test_initial_state_and_arrival():
    sc = scenarios.load("paper")
    with WorldSim(sc, P) as w:
        assert w.uav_ids == (0, 1, 2, 3, 4)
        for i in w.uav_ids:
            k = w.kin(i)
            assert k.pos_xy == sc.starts_xy[i] and k.vel_xy == (0.0, 0.0)
            t, s = sc.targets_xy[i], sc.starts_xy[i]
            assert k.yaw_rad == math.atan2(t[1] - s[1], t[0] - s[0])
        tx, ty = sc.targets_xy[3]
        w.set_kin(3, Kin((tx - 0.45, ty), (0.0, 0.0), 0.0))
        assert w.step({}, held=frozenset({3})).arrived == (3,)


def test_two_instances_are_bitwise_identical():
    sc = scenarios.load("paper")
    rng = np.random.default_rng(7)
    cmds = [{i: (float(rng.uniform(0, 2.5)), float(rng.uniform(-1, 1))) for i in range(5)}
            for _ in range(40)]
    with WorldSim(sc, P) as a, WorldSim(sc, P) as b:
        for t, c in enumerate(cmds):
            held = frozenset({4}) if t > 30 else frozenset()
            assert a.step(c, held) == b.step(c, held)
            if t % 13 == 0:
                for i in a.uav_ids:
                    fa, fb = a.render(i), b.render(i)
                    assert np.array_equal(fa.depth_mm, fb.depth_mm)
                    assert np.array_equal(fa.seg, fb.seg)
                    assert fa.cam_pos_world == fb.cam_pos_world
        for i in a.uav_ids:
            ka, kb = a.kin(i), b.kin(i)
            assert [v.hex() for v in (*ka.pos_xy, *ka.vel_xy, ka.yaw_rad)] == \
                   [v.hex() for v in (*kb.pos_xy, *kb.vel_xy, kb.yaw_rad)]


def test_close_is_idempotent():
    w = world()
    w.close()
    w.close()


def test_hiding_bodies_out_of_view_keeps_every_frame():
    # UAVs scattered and turned every way among the paper's obstacles: the bodies each camera
    # hides are exactly those that would cover none of its pixels
    sc = scenarios.load("paper", 30)
    rng = np.random.default_rng(11)
    with WorldSim(sc, P) as culled, WorldSim(sc, P, cull=False) as full:
        for t in range(24):
            c = {i: (float(rng.uniform(-2.5, 2.5)), float(rng.uniform(-2.5, 2.5))) for i in range(sc.n)}
            assert culled.step(c) == full.step(c)
            if t % 6 == 5:
                for i in culled.uav_ids:
                    fa, fb = culled.render(i, with_rgb=i % 5 == 0), full.render(i, with_rgb=i % 5 == 0)
                    assert np.array_equal(fa.depth_mm, fb.depth_mm)
                    assert np.array_equal(fa.seg, fb.seg)
                    assert (fa.rgb is None) or np.array_equal(fa.rgb, fb.rgb)
