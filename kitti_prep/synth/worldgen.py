"""Random world generation: road, buildings, poles, trees, parked and moving vehicles, people.

:func:`make_world` builds a :class:`~kitti_prep.synth.scene.World` for ``duration`` seconds of
driving from a numpy random generator. Scenarios mix an ego speed profile (cruise with speed
changes, slow down to a standstill and go, start from standstill) with traffic: vehicles ahead,
overtaking (enter from behind on the left), oncoming, crossing at an intersection, a parked car
pulling out, parked cars on both sides, pedestrians walking on the sidewalks or crossing.
"""

from __future__ import annotations

import numpy as np

from kitti_prep.synth import road as rd
from kitti_prep.synth.scene import Material, Part, SceneObject, StaticBox, World, pose_from
from kitti_prep.synth.trajectories import (
    CrossMotion,
    EgoMotion,
    Fixed,
    LaneMotion,
    SpeedProfile,
    WalkCycle,
)

_CAR_COLOURS = [
    (0.75, 0.75, 0.78), (0.15, 0.15, 0.17), (0.55, 0.08, 0.08), (0.1, 0.2, 0.45),
    (0.9, 0.9, 0.88), (0.35, 0.37, 0.4), (0.2, 0.35, 0.2), (0.6, 0.5, 0.3),
]
_FACADE_COLOURS = [
    (0.78, 0.72, 0.6), (0.7, 0.55, 0.45), (0.62, 0.62, 0.6), (0.85, 0.8, 0.7),
    (0.55, 0.45, 0.4), (0.72, 0.7, 0.75), (0.8, 0.65, 0.5),
]


def _c(rng, colours, jitter=0.05):
    base = np.array(colours[int(rng.integers(len(colours)))])
    return tuple(float(v) for v in np.clip(base + rng.uniform(-jitter, jitter, 3), 0.02, 0.98))


def vehicle_parts(rng: np.random.Generator, category: int) -> list[Part]:
    """Boxes of a car (3: body + cabin), bus (6: one body) or truck (8: cab + cargo box)."""
    colour = _c(rng, _CAR_COLOURS)
    tile = int(rng.integers(4))
    if category == 3:
        L, W = rng.uniform(3.9, 4.7), rng.uniform(1.7, 1.86)
        hb = rng.uniform(0.62, 0.75)
        body = Part(np.array([L / 2, W / 2, hb / 2]), Material("body", colour, tile, (L, 0.32)),
                    pose_from(0.0, 0.0, 0.28 + hb / 2, 0.0))
        cl, ch = L * rng.uniform(0.5, 0.6), rng.uniform(0.45, 0.58)
        cabin = Part(np.array([cl / 2, W / 2 - 0.08, ch / 2]), Material("cabin", colour, tile),
                     pose_from(-0.1 * L, 0.0, 0.28 + hb + ch / 2, 0.0))
        return [body, cabin]
    if category == 6:
        L, W, H = rng.uniform(10.5, 12.5), 2.5, rng.uniform(2.9, 3.2)
        return [Part(np.array([L / 2, W / 2, (H - 0.3) / 2]), Material("bus", colour, tile, (L, 0.3)),
                     pose_from(0.0, 0.0, 0.3 + (H - 0.3) / 2, 0.0))]
    L, W = rng.uniform(7.0, 9.0), 2.45
    cab_l, cab_h = 2.2, rng.uniform(2.5, 2.9)
    box_l, box_h = L - cab_l - 0.3, rng.uniform(3.0, 3.5)
    cab = Part(np.array([cab_l / 2, W / 2, (cab_h - 0.4) / 2]), Material("cab", colour, tile, (cab_l, 0.4)),
               pose_from(L / 2 - cab_l / 2, 0.0, 0.4 + (cab_h - 0.4) / 2, 0.0))
    cargo_col = _c(rng, [(0.9, 0.9, 0.9), (0.8, 0.3, 0.1), (0.2, 0.4, 0.7), (0.85, 0.8, 0.3)])
    cargo = Part(np.array([box_l / 2, W / 2 + 0.03, (box_h - 0.5) / 2]),
                 Material("cargo", cargo_col, tile + 1, (box_l, 0.5)),
                 pose_from(-L / 2 + box_l / 2, 0.0, 0.5 + (box_h - 0.5) / 2, 0.0))
    return [cab, cargo]


def person_parts(rng: np.random.Generator, height: float) -> list[Part]:
    """Six boxes of a person: torso, head, two legs, two arms (poses from :class:`WalkCycle`)."""
    top = _c(rng, [(0.7, 0.1, 0.1), (0.1, 0.3, 0.6), (0.85, 0.85, 0.8), (0.2, 0.2, 0.2), (0.8, 0.6, 0.1)], 0.08)
    legs = _c(rng, [(0.15, 0.18, 0.3), (0.1, 0.1, 0.1), (0.4, 0.35, 0.3)], 0.05)
    skin = _c(rng, [(0.85, 0.65, 0.5), (0.55, 0.38, 0.28), (0.95, 0.8, 0.7)], 0.03)
    h = height
    tile = int(rng.integers(4))
    return [
        Part(np.array([0.12, 0.2, 0.16 * h]), Material("cloth", top, tile)),
        Part(np.array([0.1, 0.085, 0.06 * h]), Material("skin", skin, tile)),
        Part(np.array([0.075, 0.07, 0.235 * h]), Material("cloth", legs, tile + 1)),
        Part(np.array([0.075, 0.07, 0.235 * h]), Material("cloth", legs, tile + 1)),
        Part(np.array([0.05, 0.045, 0.18 * h]), Material("cloth", top, tile)),
        Part(np.array([0.05, 0.045, 0.18 * h]), Material("cloth", top, tile)),
    ]


def _ego_profile(rng: np.random.Generator, duration: float, kind: str) -> SpeedProfile:
    v0 = float(rng.uniform(6.0, 12.0))
    if kind == "stop":
        t_stop = duration * rng.uniform(0.3, 0.5)
        brake = float(rng.uniform(2.0, 3.5))
        wait = duration * rng.uniform(0.15, 0.3)
        return SpeedProfile((t_stop - brake, t_stop, t_stop + wait, t_stop + wait + 4.0), (v0, 0.0, 0.0, 0.7 * v0))
    if kind == "start":
        t0 = duration * rng.uniform(0.1, 0.3)
        return SpeedProfile((t0, t0 + 5.0), (0.0, v0))
    times = tuple(float(x) for x in np.linspace(0.0, duration + 2.0, 4))
    speeds = tuple(float(v0 + rng.uniform(-2.5, 2.5)) for _ in times)
    return SpeedProfile(times, speeds)


def make_world(rng: np.random.Generator, duration: float, scenario: str | None = None) -> World:
    """Build a random world for ``duration`` seconds of driving.

    Args:
        rng: the random generator (all randomness comes from it).
        duration: seconds of driving the world must support.
        scenario: ego speed profile ``"cruise"``, ``"stop"`` or ``"start"``; random when None.

    Returns:
        The world, objects numbered from 1.
    """
    scenario = scenario or str(rng.choice(["cruise", "cruise", "stop", "start"]))
    profile = _ego_profile(rng, duration, scenario)
    travel = max(profile.distance(duration + 1.0), 0.0)
    has_crossing = scenario == "stop" or rng.uniform() < 0.4
    stop_s = profile.distance(1e6 if scenario != "stop" else profile.times[1])
    crossing_s = (stop_s + 14.0) if scenario == "stop" else float(rng.uniform(0.3, 1.0) * travel + 25.0)
    road = rd.make_road(rng, travel + 200.0, start=-60.0, crossing_s=crossing_s if has_crossing else None)
    ego_lane = -2 if rng.uniform() < 0.7 else -1
    l_ego = rd.lane_centre(ego_lane)
    lane_change = scenario == "cruise" and rng.uniform() < 0.3
    ego = EgoMotion(LaneMotion(road, profile, 0.0, 1.0, l_ego,
                               rd.lane_centre(-3 - ego_lane) if lane_change else None,
                               t_change=float(rng.uniform(0.2, 0.6) * duration), change_time=4.0,
                               sway=1.0, phase=float(rng.uniform(0, 6.28))))
    statics = _statics(rng, road, -40.0, travel + 170.0)
    objects = _objects(rng, road, duration, travel, ego_lane, profile, lane_change)
    return World(road=road, statics=statics, objects=objects, T_world_imu=ego.pose,
                 sky_seed=int(rng.integers(1 << 30)))


def _box_on_road(road: rd.Road, s: float, l: float, z: float, half, material, yaw_offset=0.0) -> StaticBox:
    x, y, th = road.point(s, l)
    return StaticBox(pose_from(float(x[0]), float(y[0]), z, float(th[0]) + yaw_offset),
                     np.asarray(half, dtype=np.float64), material)


def _statics(rng: np.random.Generator, road: rd.Road, s_from: float, s_to: float) -> list[StaticBox]:
    out: list[StaticBox] = []
    front = rd.KERB + rd.SIDEWALK_WIDTH
    for side in (-1.0, 1.0):
        s = s_from + rng.uniform(0, 6)
        while s < s_to:
            length = float(rng.uniform(8.0, 24.0))
            sc = s + length / 2
            if road.in_crossing(np.float32(sc), margin=length / 2 + 2.0):
                s += length + 3.0
                continue
            if rng.uniform() < 0.18:  # a wall or fence instead of a building
                h = float(rng.uniform(1.2, 2.5))
                setback = float(rng.uniform(0.0, 1.5))
                depth = 0.4
                mat = Material("wall", _c(rng, _FACADE_COLOURS, 0.1), int(rng.integers(4)))
            else:
                h = float(rng.uniform(6.0, 20.0))
                setback = float(rng.uniform(0.0, 7.0))
                depth = float(rng.uniform(8.0, 14.0))
                mat = Material("facade", _c(rng, _FACADE_COLOURS, 0.06), int(rng.integers(4)),
                               (float(rng.uniform(2.2, 3.5)), float(rng.uniform(2.8, 3.4)),
                                float(rng.uniform(0.35, 0.6)), float(rng.uniform(0.35, 0.6))))
            l = side * (front + setback + depth / 2)
            out.append(_box_on_road(road, sc, l, h / 2 - 0.3, (length / 2, depth / 2, h / 2 + 0.3), mat))
            s += length + (float(rng.uniform(0.5, 9.0)) if rng.uniform() < 0.4 else 0.2)
        # poles and trees on the sidewalk
        s = s_from + rng.uniform(0, 10)
        while s < s_to:
            if not road.in_crossing(np.float32(s), margin=1.0):
                if rng.uniform() < 0.55:
                    h = float(rng.uniform(4.5, 7.5))
                    mat = Material("pole", (0.45, 0.46, 0.48), int(rng.integers(4)))
                    out.append(_box_on_road(road, s, side * (rd.KERB + 0.45), h / 2, (0.08, 0.08, h / 2), mat))
                    if rng.uniform() < 0.5:  # a sign board on the pole
                        sign = Material("sign", _c(rng, [(0.8, 0.1, 0.1), (0.1, 0.3, 0.7), (0.9, 0.8, 0.1)]), 0)
                        out.append(_box_on_road(road, s, side * (rd.KERB + 0.45), h - 1.2, (0.03, 0.35, 0.35), sign))
                else:
                    th = float(rng.uniform(2.0, 3.2))
                    trunk = Material("trunk", (0.35, 0.25, 0.15), int(rng.integers(4)))
                    out.append(_box_on_road(road, s, side * (rd.KERB + 1.4), th / 2, (0.15, 0.15, th / 2), trunk))
                    cw = float(rng.uniform(1.0, 1.8))
                    canopy = Material("canopy", _c(rng, [(0.2, 0.45, 0.15), (0.3, 0.5, 0.2), (0.15, 0.35, 0.1)]),
                                      int(rng.integers(4)))
                    out.append(_box_on_road(road, s, side * (rd.KERB + 1.4), th + cw, (cw, cw, cw), canopy,
                                            float(rng.uniform(0, 1.5))))
            s += float(rng.uniform(12.0, 30.0))
    return out


def _objects(rng, road: rd.Road, duration: float, travel: float, ego_lane: int, ego: SpeedProfile,
             lane_change: bool):
    """Traffic that never runs into the ego vehicle: vehicles in a lane the ego uses are faster
    than the ego's top speed, pull-outs and lane changes avoid each other, crossing traffic
    passes while the ego is away from the intersection, the crossing pedestrian walks away
    from the ego's side of the road."""
    objs: list[SceneObject] = []
    v_top = max(ego.speeds)

    def add(category, behaviour, pose_fn, parts=None, part_poses=None):
        parts = parts if parts is not None else vehicle_parts(rng, category)
        objs.append(SceneObject(len(objs) + 1, category, behaviour, parts, pose_fn, part_poses))

    def vcat():
        return int(rng.choice([3, 3, 3, 3, 3, 6, 8]))

    _parked_cars(rng, add, road, travel)
    _cars_ahead(rng, add, vcat, road, duration, ego_lane, lane_change, v_top)
    _overtaking_car(rng, add, vcat, road, duration, ego_lane, ego, lane_change, v_top)
    _oncoming_cars(rng, add, vcat, road, duration, ego)
    _crossing_cars(rng, add, vcat, road, duration, ego)
    _pulling_out_car(rng, add, road, duration, ego_lane, ego, lane_change)
    _pedestrians(rng, add, road, duration, travel)
    return objs


def _parked_cars(rng, add, road: rd.Road, travel: float) -> None:
    """Parked cars on both sides of the road, in gaps away from the intersection."""
    for side in (-1.0, 1.0):
        s = -15.0 + rng.uniform(0, 8)
        while s < travel + 120.0:
            if not road.in_crossing(np.float32(s), margin=4.0) and rng.uniform() < 0.6:
                x, y, th = road.point(s, side * rd.PARKING_L + rng.uniform(-0.15, 0.15))
                yaw = float(th[0]) + (0.0 if side < 0 else np.pi) + rng.uniform(-0.04, 0.04)
                add(3, "parked", Fixed(pose_from(float(x[0]), float(y[0]), 0.0, yaw)).pose)
            s += float(rng.uniform(5.5, 9.0))


def _cars_ahead(rng, add, vcat, road: rd.Road, duration: float, ego_lane: int,
                lane_change: bool, v_top: float) -> None:
    """One or two cars ahead in the ego's lane or the neighbour lane, faster than the ego when it uses that lane."""
    for _ in range(int(rng.integers(1, 3))):
        lane = int(rng.choice([-1, -2]))
        if lane == ego_lane or lane_change:
            v = float(v_top + rng.uniform(0.5, 4.0))
        else:
            v = float(rng.uniform(5.0, 13.0))
        prof = SpeedProfile((0.0, duration), (v, v + rng.uniform(0.0, 2.0)))
        add(vcat(), "ahead", LaneMotion(road, prof, float(rng.uniform(12.0, 45.0)), 1.0, rd.lane_centre(lane),
                                        phase=float(rng.uniform(0, 6))).pose)


def _overtaking_car(rng, add, vcat, road: rd.Road, duration: float, ego_lane: int,
                    ego: SpeedProfile, lane_change: bool, v_top: float) -> None:
    """Maybe a car that starts behind the ego in the neighbour lane and overtakes it."""
    if not lane_change and rng.uniform() < 0.75:
        lane = -1 if ego_lane == -2 else -2
        v = float(max(v_top, 3.0) + rng.uniform(3.0, 6.0))
        s0 = float(-rng.uniform(6.0, 5.0 + 0.4 * duration * (v - ego.speed(0.0))))
        prof = SpeedProfile((0.0, duration), (v, v))
        add(int(rng.choice([3, 3, 3, 8])), "overtaking",
            LaneMotion(road, prof, s0, 1.0, rd.lane_centre(lane), phase=float(rng.uniform(0, 6))).pose)


def _oncoming_cars(rng, add, vcat, road: rd.Road, duration: float, ego: SpeedProfile) -> None:
    """One to three oncoming vehicles in the opposite lanes."""
    for _ in range(int(rng.integers(1, 4))):
        v = float(rng.uniform(6.0, 14.0))
        prof = SpeedProfile((0.0, duration), (v, v + rng.uniform(-1.5, 1.5)))
        s0 = float(rng.uniform(30.0, 40.0 + (v + ego.speed(0.0)) * duration))
        add(vcat(), "oncoming", LaneMotion(road, prof, s0, -1.0, rd.lane_centre(int(rng.choice([1, 2]))),
                                           phase=float(rng.uniform(0, 6))).pose)


def _crossing_cars(rng, add, vcat, road: rd.Road, duration: float, ego: SpeedProfile) -> None:
    """Crossing traffic at the intersection, timed to pass while the ego is not in it."""
    if road.crossing_s is not None:
        t_grid = np.linspace(-2.0, duration + 60.0, 2000)
        ego_s = np.array([ego.distance(float(t)) for t in t_grid])
        near = t_grid[np.abs(ego_s - road.crossing_s) < road.crossing_width / 2 + 8.0]
        for _ in range(int(rng.integers(1, 3))):
            v = float(rng.uniform(5.0, 10.0))
            direction = float(rng.choice([-1.0, 1.0]))
            t_mid = float(rng.uniform(0.2, 0.8) * duration)
            for _try in range(20):  # the crossing car is within +-10 m of the centre for 20/v s
                if near.size == 0 or np.abs(near - t_mid).min() > 12.0 / v + 0.5:
                    break
                t_mid = float(rng.uniform(-0.3, 1.3) * duration)
            u0 = -direction * v * t_mid
            lane = -direction * 1.8
            prof = SpeedProfile((0.0, duration), (v, v))
            add(vcat(), "crossing", CrossMotion(road, prof, u0, direction, lane,
                                                phase=float(rng.uniform(0, 6))).pose)


def _pulling_out_car(rng, add, road: rd.Road, duration: float, ego_lane: int, ego: SpeedProfile,
                     lane_change: bool) -> None:
    """Maybe a parked car that pulls out into the outer lane ahead of an ego in the inner one."""
    if ego_lane == -1 and not lane_change and rng.uniform() < 0.6:
        t0 = float(rng.uniform(0.0, 0.5) * duration)
        v_max = max(ego.speeds) + float(rng.uniform(1.0, 3.0))
        prof = SpeedProfile((t0, t0 + 3.0, t0 + 8.0), (0.0, float(rng.uniform(4.0, 7.0)), v_max))
        s0 = float(ego.distance(t0) + rng.uniform(18.0, 35.0))
        add(3, "pulling_out", LaneMotion(road, prof, s0, 1.0, -rd.PARKING_L, rd.lane_centre(-2),
                                         t_change=t0 + 0.5, change_time=3.5, phase=1.0).pose)


def _pedestrians(rng, add, road: rd.Road, duration: float, travel: float) -> None:
    """Pedestrians walking on the sidewalks; maybe one crossing at the zebra, away from the ego side."""
    for _ in range(int(rng.integers(2, 6))):
        side = float(rng.choice([-1.0, 1.0]))
        h = float(rng.uniform(1.55, 1.9))
        v = float(rng.uniform(0.8, 1.6))
        direction = float(rng.choice([-1.0, 1.0]))
        s0 = float(rng.uniform(8.0, 30.0 + travel))
        l = side * float(rd.KERB + rng.uniform(0.9, 2.8))
        prof = SpeedProfile((0.0, duration), (v, v))
        walk = LaneMotion(road, prof, s0, direction, l, z=rd.KERB_HEIGHT, sway=0.0)
        add(1, "walking", walk.pose, person_parts(rng, h), WalkCycle(h, v, float(rng.uniform(0, 6.28))))
    if road.crossing_s is not None and rng.uniform() < 0.5:  # crossing at the zebra, away from the ego side
        h = float(rng.uniform(1.6, 1.85))
        v = 1.3
        prof = SpeedProfile((0.0, duration), (v, v))
        cross = CrossMotion(road, prof, float(rng.uniform(0.3, 3.0)), 1.0, -road.crossing_width / 2 - 3.0)
        add(1, "crossing", cross.pose, person_parts(rng, h), WalkCycle(h, v, 0.3))

def make_crossing_world(rng: np.random.Generator, duration: float, *, fx: float = 721.5377,
                        frame_dt: float = 0.1036, speed_px: tuple[float, float] = (40.0, 70.0),
                        pairs: int = 1, singles: int = 1, parked: bool = True) -> World:
    """A hard-traffic world: fast vehicles crossing close in front of a slow ego vehicle.

    The ego vehicle creeps (0-2 m/s) towards an intersection 14-24 m ahead and stays before it.
    Cross traffic moves at an image speed drawn from ``speed_px`` (pixels per frame at the
    intersection's depth, for a camera of focal length ``fx`` pixels and frames ``frame_dt``
    seconds apart): at 40-70 px/frame a car's mask overlaps little with its own mask in the next
    frame. ``pairs`` pairs of vehicles drive in opposite directions on the two lanes of the cross
    street (3.6 m apart in depth) and meet in view in mid-sequence, so the nearer one partly hides
    the farther one; ``singles`` more enter at an image border during the sequence. ``parked``
    adds parked cars on both sides of the main road (static neighbours that the fast vehicles
    pass).

    Args:
        rng: the random generator (all randomness comes from it).
        duration: seconds of the sequence.
        fx, frame_dt: focal length (pixels) and frame interval (seconds) the speeds refer to.
        speed_px: (low, high) image speed of the crossing vehicles, pixels per frame.
        pairs, singles: numbers of meeting pairs and of single crossing vehicles.
        parked: whether parked cars line the main road.

    Returns:
        The world, objects numbered from 1 (buildings are left out: only the masks matter).
    """
    v_ego = float(rng.uniform(0.0, 2.0))
    crossing_s = float(rng.uniform(14.0, 24.0)) + v_ego * duration
    road = rd.make_road(rng, crossing_s + 120.0, start=-60.0, crossing_s=crossing_s)
    ego_lane = int(rng.choice([-1, -2]))
    profile = SpeedProfile((0.0, duration), (v_ego, v_ego))
    ego = EgoMotion(LaneMotion(road, profile, 0.0, 1.0, rd.lane_centre(ego_lane),
                               phase=float(rng.uniform(0, 6.28))))
    objs: list[SceneObject] = []

    def add(category: int, behaviour: str, pose_fn) -> None:
        objs.append(SceneObject(len(objs) + 1, category, behaviour, vehicle_parts(rng, category),
                                pose_fn))

    def cross(direction: float, lane: float, t_meet: float, u_meet: float) -> None:
        depth = crossing_s + lane - v_ego * t_meet  # along the road, from the ego camera
        v = float(rng.uniform(*speed_px)) * max(depth, 5.0) / (fx * frame_dt)
        prof = SpeedProfile((0.0, duration), (v, v))
        add(int(rng.choice([3, 3, 3, 8])), "crossing",
            CrossMotion(road, prof, u_meet - direction * v * t_meet, direction, lane,
                        phase=float(rng.uniform(0, 6))).pose)

    for _ in range(pairs):
        t_meet = float(rng.uniform(0.35, 0.65) * duration)
        u_meet = float(rng.uniform(-3.0, 3.0)) + rd.lane_centre(ego_lane)
        cross(1.0, -1.8, t_meet, u_meet)
        cross(-1.0, 1.8, t_meet + float(rng.uniform(-0.05, 0.05)), u_meet)
    for _ in range(singles):  # in front of the ego 0.5-0.9 s before or after mid-sequence:
        direction = float(rng.choice([-1.0, 1.0]))  # it enters or leaves at a border in view
        t_centre = 0.5 * duration + float(rng.choice([-1.0, 1.0]) * rng.uniform(0.5, 0.9))
        cross(direction, direction * -1.8, t_centre, rd.lane_centre(ego_lane))
    if parked:
        for side in (-1.0, 1.0):
            s = float(rng.uniform(2.0, 8.0))
            while s < crossing_s - 8.0:
                if rng.uniform() < 0.6:
                    x, y, th = road.point(s, side * rd.PARKING_L)
                    yaw = float(th[0]) + (0.0 if side < 0 else np.pi)
                    add(3, "parked", Fixed(pose_from(float(x[0]), float(y[0]), 0.0, yaw)).pose)
                s += float(rng.uniform(5.5, 9.0))
    return World(road=road, statics=[], objects=objs, T_world_imu=ego.pose,
                 sky_seed=int(rng.integers(1 << 30)))
