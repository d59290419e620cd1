"""People (pedestrians, cyclists) and the camera's motion variety (creep, parked stretches, lane
changes) of the synthetic world, all opt-in.

The flow on people is checked against the projection of their own 3-D motion (their poses at
both frames, computed here) and against the photometric identity (frame 2 warped by the flow
reproduces frame 1 on their pixels); the camera's new paths against the ground truth of the
static scene (rigid flow of depth and T12, disparity = baseline fx / depth).
"""
from __future__ import annotations

import numpy as np
import pytest
import torch

from udf_lib.data import synthetic as syn
from udf_lib.geometry import rigid_flow
from udf_lib.warp import backward_warp

SIZE = (416, 128)
LENGTH = 300.0
NEW = {"pedestrians": 0.0, "cyclists": 0.0, "camera_creep": 0.0, "lane_changes": 0.0,
       "parked_stretches": 0.0}
GT_FIELDS = ("depth1", "depth2", "disp1", "disp1_right", "flow", "flow_occ_valid",
             "flow_noc_valid", "disp_occ_valid", "disp_noc_valid", "obj_map", "T12")


def _t(x: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(np.ascontiguousarray(x)).double()


def _person_in_view(world: syn.World, kinds: tuple[str, ...], lo: float, hi: float):
    """The first frame and person of ``kinds`` that moves and is ``lo``-``hi`` m ahead."""
    for frame in range(3, world.n_frames - 2):
        inv = np.linalg.inv(world.camera_pose(frame))
        for p in world.people.people:
            if p.kind not in kinds:
                continue
            P1, P2 = world.people.pose(p, frame), world.people.pose(p, frame + 1)
            c = inv @ P1[:, 3]
            if lo < c[2] < hi and abs(c[0]) < 0.6 * c[2] and np.abs(P2 - P1).max() > 0.05:
                return frame, p
    raise AssertionError(f"no {kinds} in view")


def _check_person_flow(world: syn.World, frame: int, person) -> np.ndarray:
    """Render the pair; on the person's pixels the flow is the projection of its rigid motion,
    the disparity baseline fx / depth, and frame 2 warped by the flow gives frame 1."""
    s = syn.render_sample(world, frame, SIZE)
    on = s.obj_map == person.k
    assert on.sum() > 30, on.sum()
    h, w = s.depth1.shape
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    X = np.stack([(u - s.K[0, 2]) / s.K[0, 0], (v - s.K[1, 2]) / s.K[1, 1], np.ones_like(u)],
                 -1)[on] * s.depth1[on, None]
    Xw = X @ s.pose1[:3, :3].T + s.pose1[:3, 3]
    P1, P2 = world.people.pose(person, frame), world.people.pose(person, frame + 1)
    local = (Xw - P1[:3, 3]) @ P1[:3, :3]                     # on the person: rigid with it
    Xw2 = local @ P2[:3, :3].T + P2[:3, 3]
    X2 = (Xw2 - s.pose2[:3, 3]) @ s.pose2[:3, :3]
    uv2 = X2[:, :2] / X2[:, 2:] * s.K[[0, 1], [0, 1]] + s.K[[0, 1], [2, 2]]
    np.testing.assert_allclose(s.flow[on], uv2 - np.stack([u[on], v[on]], -1), atol=2e-3)
    np.testing.assert_allclose(s.disp1[on], s.baseline * s.K[0, 0] / s.depth1[on], rtol=1e-5)
    # it moves by itself: its flow is not the rigid flow of the camera's motion
    rig = rigid_flow(_t(s.depth1)[None, None], _t(s.T12)[None], _t(s.K)[None])[0]
    rig = rig.permute(1, 2, 0).numpy()
    assert np.median(np.linalg.norm(rig[on] - s.flow[on], axis=-1)) > 0.2
    noc = on & s.flow_noc_valid
    assert noc.sum() > 15, noc.sum()
    flow = _t(s.flow).permute(2, 0, 1)[None]
    warped, _ = backward_warp(_t(s.left2).permute(2, 0, 1)[None], flow)
    err = (warped[0] - _t(s.left1).permute(2, 0, 1)).abs().mean(0).numpy()
    assert err[noc].mean() < 0.03, err[noc].mean()
    return s


def test_defaults_change_nothing():
    """The new fields at their defaults give the same bytes; people on leave the layout, the
    traffic and the camera's path as they were."""
    plain = syn.make_world(seed=1, length=LENGTH, **syn.IDEAL_CAMERA)
    explicit = syn.make_world(seed=1, length=LENGTH, **NEW, **syn.IDEAL_CAMERA)
    a, b = syn.render_sample(plain, 30, (160, 64)), syn.render_sample(explicit, 30, (160, 64))
    for name in GT_FIELDS + ("left1", "right1", "left2", "right2"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert plain.people is None and plain.traffic.plan is None
    crowd = syn.make_world(seed=1, length=LENGTH, pedestrians=0.05, cyclists=0.02)
    assert np.array_equal(plain.traffic.s_cam, crowd.traffic.s_cam)
    assert np.array_equal(plain.static.centre, crowd.static.centre)
    assert [c.s0 for c in plain.cars] == [c.s0 for c in crowd.cars]
    assert crowd.traffic.first_gid > max(p.gid for p in crowd.people.people) + 16
    moved = syn.make_world(seed=1, length=LENGTH, camera_creep=1.0)
    assert np.array_equal(plain.static.centre, moved.static.centre)
    assert not np.array_equal(plain.traffic.s_cam[:50], moved.traffic.s_cam[:50])


def test_pedestrians_walk_stand_cross_and_their_flow_is_exact():
    world = syn.make_world(seed=2, length=LENGTH, pedestrians=0.06, **syn.IDEAL_CAMERA)
    people = world.people.people
    kinds = {p.kind for p in people}
    assert kinds == {"walk", "stand", "cross"}, kinds
    speeds = np.array([abs(p.v) for p in people if p.kind in ("walk", "cross")])
    assert speeds.min() >= 0.1 and speeds.max() <= 0.17
    parts = people[0].parts
    assert len(parts) == 7 and 1.0 < -parts[-1][1][1] + parts[-1][2][0] < 2.0    # head top
    frame, person = _person_in_view(world, ("walk", "cross"), 5.0, 14.0)
    _check_person_flow(world, frame, person)


def test_cyclists_ride_both_ways_and_their_flow_is_exact():
    world = syn.make_world(seed=3, length=LENGTH, cyclists=0.03, **syn.IDEAL_CAMERA)
    bikes = world.people.people
    assert {p.kind for p in bikes} == {"bike"}
    v = np.array([p.v for p in bikes])
    assert (v > 0).any() and (v < 0).any() and np.all((np.abs(v) >= 0.3) & (np.abs(v) <= 0.6))
    off = np.abs([p.off for p in bikes])
    assert np.allclose(off, world.layout.road_edge - 0.38)
    frame, bike = _person_in_view(world, ("bike",), 5.0, 16.0)
    _check_person_flow(world, frame, bike)


def test_people_never_meet_cars_or_each_other():
    """At every frame, a person's centre is more than 1.2 m from every car's (half a car's
    width plus a person's) and 0.6 m from every other person's."""
    world = syn.make_world(seed=4, length=LENGTH, pedestrians=0.08, cyclists=0.03)
    frames = np.arange(world.n_frames)
    pts = []
    for p in world.people.people:
        s, off = p.coords(frames)
        x, z, _ = world.layout.road.frame_at(s, off)
        pts.append(np.stack([x, z], -1))
    pts = np.stack(pts)                                          # (P, n, 2)
    for car in world.cars:
        c = np.stack([world.car_pose(car, f)[[0, 2], 3] for f in frames])
        assert np.linalg.norm(pts - c, axis=-1).min() > 1.2, car
    walkers = pts[[p.kind != "bike" for p in world.people.people]]
    for i in range(len(walkers)):
        d = np.linalg.norm(walkers[i + 1:] - walkers[i], axis=-1)
        assert d.size == 0 or d.min() > 0.55, i


def _runs(mask: np.ndarray) -> list[int]:
    """Lengths of the runs of true values of ``mask``."""
    edges = np.diff(np.r_[0, mask.astype(int), 0])
    return list(np.flatnonzero(edges < 0) - np.flatnonzero(edges > 0))


def _check_static_gt(world: syn.World, frame: int, size=(208, 64)) -> syn.Sample:
    """Rigid flow of depth and T12 = the ground-truth flow on the static scene's pixels;
    disparity = baseline fx / depth."""
    s = syn.render_sample(world, frame, size)
    rig = rigid_flow(_t(s.depth1)[None, None], _t(s.T12)[None], _t(s.K)[None])[0]
    static = (s.obj_map == 0) & s.flow_noc_valid
    assert static.mean() > 0.4
    assert np.abs(rig.permute(1, 2, 0).numpy() - s.flow)[static].max() < 1e-3
    np.testing.assert_allclose(s.disp1 * s.depth1, s.baseline * s.K[0, 0], rtol=1e-5)
    return s


def test_camera_creep_gives_creeping_frames():
    base = syn.make_world(seed=5, length=LENGTH)
    world = syn.make_world(seed=5, length=LENGTH, camera_creep=1.0, **syn.IDEAL_CAMERA)
    cfg = world.config
    v = np.diff(world.traffic.s_cam)
    creeping = (v >= 0.1 - 1e-9) & (v <= 0.4 + 1e-9)
    assert max(_runs(creeping)) >= 20
    assert creeping.sum() > 2 * (np.diff(base.traffic.s_cam) <= 0.4).sum() + 20
    dv = np.diff(v)
    assert dv.max() <= cfg.acceleration + 1e-9 and np.all(v >= 0)
    assert np.all((dv >= -cfg.deceleration - 1e-9) | (v[1:] == 0) | (np.r_[v[2:], 0.0] == 0))
    frame = int(np.flatnonzero(creeping)[10])
    s = _check_static_gt(world, frame)
    assert 0.1 - 1e-6 < np.linalg.norm(s.T12[:3, 3]) < 0.4 + 1e-6


def test_parked_stretches_stand_long_while_traffic_moves():
    world = syn.make_world(seed=6, length=600.0, parked_stretches=1.0, stop_probability=0.0,
                           **syn.IDEAL_CAMERA)
    v = np.diff(world.traffic.s_cam)
    long = [(a, b) for a, b in world.traffic.standing if b - a >= 20]
    assert long and all(b - a <= 60 for a, b in world.traffic.standing)
    assert max(_runs(v == 0)) >= 20
    lead = [c for c in world.cars if c.kind == "lead"]
    frames = np.arange(world.n_frames)
    for i, c in enumerate(lead):             # they follow, never closer than 6 m to anything
        ahead = world.traffic.car_s(c, frames)
        behind = world.traffic.s_cam if i == 0 else world.traffic.car_s(lead[i - 1], frames)
        assert np.min(ahead - behind) >= 6.0
    for a, b in long:
        s = _check_static_gt(world, a + 5)
        np.testing.assert_allclose(s.T12, np.eye(4), atol=1e-12)
        if (s.obj_map > 0).any():            # the traffic moves in front of a standing camera
            assert np.abs(s.flow[s.obj_map > 0]).max() > 0.5
            return
    raise AssertionError("no moving object in view of a parked camera")


def test_lane_changes_move_the_camera_to_the_next_lane_and_back():
    world = syn.make_world(seed=7, length=600.0, lane_changes=1.0, lanes_per_direction=(2,),
                           **syn.IDEAL_CAMERA)
    plan, tr = world.traffic.plan, world.traffic
    assert plan.changes
    off = tr.camera_off(tr.s_cam)
    lw, base = world.config.lane_width, world.layout.camera_offset
    assert np.isclose(off.max(), base + lw) and np.isclose(off[0], base)
    assert np.all(np.abs(np.diff(off)) <= 0.15 * np.diff(tr.s_cam) + 1e-9)      # smooth
    a, l1 = plan.changes[0][:2]                              # half-way over, going out
    shifted = np.flatnonzero((tr.s_cam > a + 0.3 * l1) & (tr.s_cam < a + 0.7 * l1))
    frame = int(shifted[len(shifted) // 2])
    P = world.camera_pose(frame)
    s_road, o_road = world.layout.road.coords(np.array([P[0, 3]]), np.array([P[2, 3]]))
    assert abs(o_road[0] - off[frame]) < 0.02
    # the camera is turned towards the next lane (its heading is the path's)
    psi = world.layout.place(float(tr.s_cam[frame]), 0.0)[2]
    assert np.arctan2(P[0, 2], P[2, 2]) - psi > 0.02
    # no car of that lane meets it
    frames = np.arange(world.n_frames)
    for c in world.cars:
        if c.kind == "lane" and c.lane_off > 0:
            near = np.abs(tr.car_s(c, frames) - tr.s_cam) < 6.0
            assert not np.any(near & (np.abs(off - c.lane_off) < 2.0)), c
    _check_static_gt(world, frame)


def test_world_overrides_parse_and_check_the_new_fields():
    out = syn.world_overrides("pedestrians=0.05; cyclists=0.02; camera_creep=0.3; "
                              "lane_changes=0.2; parked_stretches=0.1")
    assert out == {"pedestrians": 0.05, "cyclists": 0.02, "camera_creep": 0.3,
                   "lane_changes": 0.2, "parked_stretches": 0.1}
    for bad in ("pedestrians=-0.1", "cyclists=nan", "camera_creep=1.5", "lane_changes=x",
                "parked_stretches=inf", "pedestrians=0.9"):
        with pytest.raises(ValueError):
            syn.world_overrides(bad)
