"""Surface patterns (albedo) of the ground and of box materials, as functions of surface points.

Every function takes surface coordinates in metres in the surface's own frame (road coordinates
``(s, l)`` for the ground, box-local coordinates for boxes) and the pixel footprint on the surface
(metres), and returns RGB albedo in [0, 1] as float32 (N, 3). Because boxes are textured in their
own frame, textures move rigidly with objects.
"""

from __future__ import annotations

import numpy as np

from kitti_prep.synth import road as rd
from kitti_prep.synth.scene import Material
from kitti_prep.synth.textures import TextureBank, coverage, periodic_coverage

F32 = np.float32


def _rgb(colour, shade: np.ndarray) -> np.ndarray:
    return np.asarray(colour, F32)[None, :] * shade[:, None]


def _mix(base: np.ndarray, colour, amount: np.ndarray) -> np.ndarray:
    c = np.asarray(colour, F32)[None, :]
    return base + (c - base) * amount[:, None]


def ground_albedo(bank: TextureBank, road: rd.Road, s, l, fp, kind: np.ndarray) -> np.ndarray:
    """Albedo of ground points at road coordinates ``(s, l)``.

    Args:
        kind: 0 road surface, 1 sidewalk top, 2 kerb face (vertical; ``l`` is then the height).
    """
    n = s.shape[0]
    out = np.empty((n, 3), F32)
    tex = bank.sample("speckle", 0, s, l, 0.01, fp)
    road_m = kind == 0
    if road_m.any():
        ss, ll, f = s[road_m], l[road_m], fp[road_m]
        shade = F32(0.34) * (1 + F32(0.18) * tex[road_m])
        base = _rgb((1.0, 1.0, 1.02), shade)
        al = np.abs(ll)
        paint = np.zeros_like(ss)
        inside = al < F32(rd.KERB)
        if road.crossing_s is not None:
            cross = road.in_crossing(ss)
            inside &= ~cross
        paint = np.maximum(paint, coverage(al - F32(0.12), 0.06, f) * inside)
        dash = periodic_coverage(ss, 9.0, 3.0, f)
        paint = np.maximum(paint, coverage(al - F32(rd.LANE_WIDTH), 0.07, f) * dash * inside)
        paint = np.maximum(paint, coverage(al - F32(2 * rd.LANE_WIDTH), 0.08, f) * inside)
        if road.crossing_s is not None:
            z0 = F32(road.crossing_s - road.crossing_width / 2)
            zebra = coverage(ss - (z0 - F32(3.0)), 1.5, f) * periodic_coverage(ll, 1.0, 0.5, f)
            stop = coverage(ss - (z0 - F32(5.3)), 0.25, f) * (ll < 0) * (al < F32(2 * rd.LANE_WIDTH))
            paint = np.maximum(paint, np.maximum(zebra, stop) * (al < F32(rd.KERB)))
        paint *= F32(0.85) + F32(0.15) * np.clip(tex[road_m], -1, 1)
        out[road_m] = _mix(base, (0.86, 0.86, 0.84), paint)
    side = kind == 1
    if side.any():
        ss, ll, f = s[side], l[side], fp[side]
        blocks = bank.sample("blocks", 1, ss, ll, 0.01, f)
        shade = F32(0.58) * (1 + F32(0.12) * blocks)
        base = _rgb((1.0, 0.97, 0.93), shade)
        joints = np.maximum(periodic_coverage(ss, 0.6, 0.02, f), periodic_coverage(ll, 0.6, 0.02, f))
        out[side] = _mix(base, (0.3, 0.3, 0.3), joints * F32(0.7))
    kerb = kind == 2
    if kerb.any():
        shade = F32(0.7) * (1 + F32(0.1) * tex[kerb])
        out[kerb] = _rgb((1.0, 1.0, 0.98), shade)
    return out


def sky_colour(bank: TextureBank, elevation: np.ndarray, azimuth: np.ndarray, seed: int, fx: float) -> np.ndarray:
    """Sky colour for view directions (elevation, azimuth in radians), float32 (N, 3)."""
    e = np.clip(elevation * F32(2.5), 0, 1)[:, None]
    horizon = np.array([0.86, 0.89, 0.93], F32)[None]
    zenith = np.array([0.42, 0.58, 0.86], F32)[None]
    col = horizon + (zenith - horizon) * e
    fp = np.full(elevation.shape, F32(1.0 / fx), F32)
    cloud = bank.sample("smooth", seed, azimuth * F32(4.0), elevation * F32(8.0), 0.0005, fp * F32(4))
    return col + F32(0.05) * np.clip(cloud, -2, 2)[:, None]


def box_albedo(bank: TextureBank, mat: Material, half: np.ndarray, p: np.ndarray, axis: np.ndarray,
               sign: np.ndarray, fp: np.ndarray) -> np.ndarray:
    """Albedo of box surface points.

    Args:
        mat: the box material.
        half: half extents of the box (3,), metres.
        p: hit points in the box frame, (N, 3) float32.
        axis: face axis 0/1/2 (x/y/z faces), (N,) int.
        sign: face side +1/-1, (N,).
        fp: pixel footprint, metres, (N,).
    """
    a_idx = np.array([1, 0, 0])[axis]
    b_idx = np.array([2, 2, 1])[axis]
    rows = np.arange(p.shape[0])
    a = p[rows, a_idx] + half[a_idx].astype(F32)  # from the face's corner, metres
    b = p[rows, b_idx] + half[b_idx].astype(F32)
    ha = half[a_idx].astype(F32)
    hb = half[b_idx].astype(F32)
    vertical = axis != 2
    k = mat.kind
    if k in ("facade", "wall"):
        return _building_albedo(bank, mat, a, b, ha, vertical, fp)
    if k in ("pole", "sign", "trunk", "canopy", "cloth", "skin"):
        return _plain_albedo(bank, mat, a, b, ha, hb, axis, fp)
    return _vehicle_albedo(bank, mat, half, a, b, ha, hb, axis, sign, vertical, fp)


def _building_albedo(bank: TextureBank, mat: Material, a: np.ndarray, b: np.ndarray, ha,
                     vertical: np.ndarray, fp: np.ndarray) -> np.ndarray:
    """Facades (windows, doors) and walls: block texture, grey roofs. ``a``, ``b``: face
    coordinates from the face's corner (metres); ``ha``: half extent along ``a``."""
    k = mat.kind
    tile = mat.tile
    tex = bank.sample("blocks", tile, a, b, 0.01, fp)
    shade = 1 + F32(0.14) * tex
    col = _rgb(mat.colour, shade)
    if k == "facade":
        wx, wz, fa, fb = mat.params
        win = periodic_coverage(a + F32(wx * fa / 2), wx, wx * fa, fp) * periodic_coverage(
            b - F32(0.9) + F32(wz * fb / 2), wz, wz * fb, fp)
        win *= (b > F32(1.0)) & vertical & (a > F32(0.6)) & (a < 2 * ha - F32(0.6))
        glass = _rgb((0.18, 0.22, 0.28), 1 - F32(0.25) * tex)
        col = col + (glass - col) * win[:, None]
        door = coverage(b - F32(1.1), 1.1, fp) * periodic_coverage(a, 13.0, 1.4, fp) * vertical
        col = _mix(col, (0.25, 0.18, 0.12), door)
    roof = ~vertical
    col[roof] = _rgb((0.3, 0.3, 0.32), 1 + F32(0.2) * tex[roof])
    return col


def _plain_albedo(bank: TextureBank, mat: Material, a: np.ndarray, b: np.ndarray, ha, hb,
                  axis: np.ndarray, fp: np.ndarray) -> np.ndarray:
    """Poles, signs (with a white border on their faces), trunks, canopies, cloth and skin."""
    k = mat.kind
    tile = mat.tile
    amount = {"pole": 0.12, "sign": 0.05, "trunk": 0.35, "canopy": 0.45, "cloth": 0.2, "skin": 0.08}[k]
    tex = bank.sample("blocks" if k in ("trunk", "canopy") else "smooth", tile, a, b, 0.01, fp)
    col = _rgb(mat.colour, 1 + F32(amount) * tex)
    if k == "sign":
        border = 1 - coverage(a - ha, ha - F32(0.05), fp) * coverage(b - hb, hb - F32(0.05), fp)
        col = _mix(col, (0.95, 0.95, 0.95), border * (axis == 0))
    return col


def _vehicle_albedo(bank: TextureBank, mat: Material, half: np.ndarray, a: np.ndarray,
                    b: np.ndarray, ha, hb, axis: np.ndarray, sign: np.ndarray,
                    vertical: np.ndarray, fp: np.ndarray) -> np.ndarray:
    """Vehicle parts: wheels, doors, lamps and plates of car bodies; bus, cab and cargo
    windows and stripes; cabin glass."""
    k = mat.kind
    tile = mat.tile
    tex = bank.sample("smooth", tile, a, b, 0.01, fp)
    col = _rgb(mat.colour, 1 + F32(0.06) * tex)
    side = axis == 1
    front = (axis == 0) & (sign > 0)
    back = (axis == 0) & (sign < 0)
    glass = _rgb((0.08, 0.1, 0.12), 1 + F32(0.6) * tex)
    if k in ("body", "bus", "cab", "cargo"):
        L = float(mat.params[0]) if mat.params else 2 * float(half[0])
        ground_gap = float(mat.params[1]) if len(mat.params) > 1 else 0.3
        if k != "cargo" or L > 0:
            # wheels: dark discs on the sides, centred just below the box's bottom edge
            r = F32(0.33 if k == "body" else 0.48)
            wc = (0.32 * L, -0.32 * L) if k == "body" else ((0.36 * L, -0.3 * L) if k == "bus" else (0.0,))
            wheel = np.zeros_like(a)
            for x in wc:
                dx = (a - ha) - F32(x)
                dz = b + F32(ground_gap) - r
                wheel = np.maximum(wheel, coverage(np.sqrt(dx * dx + dz * dz), float(r), fp))
            col = _mix(col, (0.06, 0.06, 0.06), wheel * side * (k != "cargo"))
        if k == "body":
            doors = np.maximum(coverage(a - ha - F32(0.12 * L), 0.012, fp), coverage(a - ha + F32(0.1 * L), 0.012, fp))
            col = _mix(col, (0.05, 0.05, 0.05), doors * side * (b > F32(0.1)))
            lamp_a = np.minimum(np.abs(a - F32(0.25)), np.abs(a - (2 * ha - F32(0.25))))
            lamps = coverage(lamp_a, 0.17, fp) * coverage(b - (2 * hb - F32(0.12)), 0.07, fp)
            col = _mix(col, (0.95, 0.95, 0.85), lamps * front)
            col = _mix(col, (0.75, 0.05, 0.05), lamps * back)
            plate = coverage(a - ha, 0.26, fp) * coverage(b - hb, 0.06, fp)
            col = _mix(col, (0.92, 0.92, 0.88), plate * (axis == 0))
        if k == "bus":
            band = coverage(b - F32(1.95), 0.6, fp) * (1 - periodic_coverage(a, 1.3, 0.12, fp))
            wind = coverage(b - F32(1.8), 0.75, fp) * coverage(a - ha, ha - F32(0.15), fp)
            col = col + (glass - col) * (band * side + wind * front)[:, None]
        if k == "cab":
            wind = coverage(b - (2 * hb - F32(0.55)), 0.42, fp) * coverage(a - ha, ha - F32(0.12), fp)
            door = coverage(b - (2 * hb - F32(0.6)), 0.35, fp) * coverage(a - ha, ha - F32(0.45), fp)
            col = col + (glass - col) * (wind * front + door * side)[:, None]
        if k == "cargo":
            stripe = coverage(b - F32(0.6), 0.15, fp)
            col = _mix(col, (0.15, 0.15, 0.2), stripe * vertical)
            col = col * (1 + F32(0.1) * bank.sample("blocks", tile, a, b, 0.03, fp))[:, None]
        return col
    if k == "cabin":
        pillar = F32(0.14)
        wind = coverage(a - ha, ha - pillar, fp) * coverage(b - hb, hb - F32(0.06), fp)
        col = col + (glass - col) * (wind * vertical)[:, None]
        return col
    return col
