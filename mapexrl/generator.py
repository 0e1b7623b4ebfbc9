"""Procedural floor plans that look like the KTH campus maps, written in MapEx format.

A plan is built from axis-aligned rectangles that tile the building footprint:

* one or two long horizontal corridors (two for deep buildings), optionally joined or extended
  by vertical corridors, which gives I, L, T, +, comb, loop and grid corridor layouts;
* bands of rooms on both sides of every corridor, cut into strips of varied width (offices
  ~2.5-4 m, medium rooms 4-7 m, halls 7-12 m) and, where a band is deep, into front/back rooms;
* a few extras drawn from the seed: lobbies (rooms open to the corridor), L-shaped rooms
  (merged neighbours), corner notches in the outline, 0-2 exterior doors.

Rooms get walls 3-5 px thick (exterior walls up to 6 px) centred on the rectangle boundaries;
corridor rectangles are not separated by walls. Doors (0.9-1.5 m, never under 0.8 m) are cut
along a spanning tree of the room adjacency graph rooted at the corridors, so every room can be
reached, plus a few extra doors. Each plan is verified (free space connected inside the
building, a robot of 0.3 m radius can reach every room, outer wall closed when there are no
exterior doors) and redrawn from the same random stream if a check fails, so the result stays a
pure function of the seed.

Output format (as the KTH maps used by MapEx), at 0.05 m/px:

* ``occ_map``: uint8, 0 = wall, 254 = not a wall (rooms, doorways and the outside);
* ``valid_space``: uint8 room labels, 0 on walls, door gaps and outside; 1..N for the rooms,
  corridors included (each corridor rectangle and lobby is its own label, like the KTH
  corridor polygons).

Note: unlike the KTH files, where labels also cover wall pixels and the building reaches to
~2 px of the image border, generated plans keep label 0 on walls and a 1-3 m outside margin.
"""
from __future__ import annotations

import os
import pathlib
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

__all__ = [
    "GeneratedPlan",
    "generate_floor_plan",
    "write_mapex",
    "generate_dataset",
    "check_plan",
    "RESOLUTION_M",
    "HEIGHT_RANGE_M",
    "WIDTH_RANGE_M",
]

RESOLUTION_M = 0.05
HEIGHT_RANGE_M = (13.0, 45.0)
WIDTH_RANGE_M = (40.0, 135.0)
WALL_VALUE = 0
FREE_VALUE = 254
MAX_LABELS = 255

_MIN_ROOM_PX = 50          # 2.5 m: smallest room side
_MIN_PIECE_PX = 60         # 3 m: smallest band piece next to a vertical corridor
_DOOR_MIN_PX = 18          # 0.9 m (>= 0.8 m even after MapEx's 2x2 down-sampling)
_DOOR_MAX_PX = 30          # 1.5 m
_ROBOT_CLEAR_PX = 6        # 0.3 m robot radius, used by the passability check
_MAX_ATTEMPTS = 25

_OUTSIDE, _CORRIDOR = 0, 1   # wall groups; rooms are groups >= 2


@dataclass(frozen=True, eq=False)
class GeneratedPlan:
    """One generated floor plan in MapEx format (0.05 m/px).

    Attributes:
        map_id: folder name used by :func:`write_mapex`.
        occ_map: uint8 [H, W], values {0, 254}; 0 = wall.
        valid_space: uint8 [H, W] room labels, 0 = wall / doorway / outside, 1..N = rooms
            (corridors included), every id 1..N present.
        info: layout facts (layout type, wall thickness, room count, ...); not written to disk.
    """

    map_id: str
    occ_map: np.ndarray
    valid_space: np.ndarray
    info: dict = field(default_factory=dict, compare=False, repr=False)

    @property
    def n_rooms(self) -> int:
        return int(self.valid_space.max())


# ----------------------------------------------------------------------------------------------
# small helpers
# ----------------------------------------------------------------------------------------------

def _px(metres: float) -> int:
    return int(round(metres / RESOLUTION_M))


def _shift_or(mask: np.ndarray, lo: int, hi: int, axis: int) -> np.ndarray:
    """Dilate ``mask`` along ``axis``: a True cell at i sets i+lo .. i+hi (inclusive)."""
    out = mask.copy()
    n = mask.shape[axis]
    for o in range(lo, hi + 1):
        if o == 0 or abs(o) >= n:
            continue
        if axis == 0:
            if o > 0:
                out[o:] |= mask[:-o]
            else:
                out[:o] |= mask[-o:]
        else:
            if o > 0:
                out[:, o:] |= mask[:, :-o]
            else:
                out[:, :o] |= mask[:, -o:]
    return out


def _dilate_square(mask: np.ndarray, size: int) -> np.ndarray:
    """Dilate with a ``size`` x ``size`` square; offsets -size//2 .. size-1-size//2."""
    lo = -(size // 2)
    hi = size - 1 + lo
    return _shift_or(_shift_or(mask, lo, hi, 0), lo, hi, 1)


_EIGHT = np.ones((3, 3), dtype=bool)


# ----------------------------------------------------------------------------------------------
# layout (building coordinates: rows 0..h, cols 0..w, half-open rectangles)
# ----------------------------------------------------------------------------------------------

class _Layout:
    def __init__(self) -> None:
        self.rects: list[list] = []   # [y0, y1, x0, x1, kind, group]
        self.next_group = 2
        self.absorbed: set[int] = set()     # room groups that own a corridor end piece
        self.layout = ""

    def add(self, y0, y1, x0, x1, kind, group=None) -> int:
        if group is None:
            if kind == "room":
                group = self.next_group
                self.next_group += 1
            elif kind in ("corridor", "lobby"):
                group = _CORRIDOR
            else:
                group = _OUTSIDE
        self.rects.append([int(y0), int(y1), int(x0), int(x1), kind, int(group)])
        return len(self.rects) - 1


def _draw_width(rng, style) -> float:
    k = rng.choice(3, p=style)
    if k == 0:
        return rng.uniform(2.5, 4.0)
    if k == 1:
        return rng.uniform(4.0, 7.0)
    return rng.uniform(7.0, 12.0)


def _partition(rng, length: int, style, first_min: int = 0, last_min: int = 0) -> list[int]:
    """Cut ``length`` px into strip widths >= _MIN_ROOM_PX (first >= first_min, last >= last_min)."""
    if length < 2 * _MIN_ROOM_PX:
        return [length]
    widths: list[int] = []
    remaining = length
    while True:
        wpx = _px(_draw_width(rng, style))
        if not widths and first_min:
            wpx = max(wpx, first_min)
        if remaining - wpx < _MIN_ROOM_PX:
            if remaining > _px(12.0) and remaining >= 2 * _MIN_ROOM_PX:
                half = remaining // 2 + int(rng.integers(-remaining // 8, remaining // 8 + 1))
                half = min(max(half, _MIN_ROOM_PX), remaining - _MIN_ROOM_PX)
                widths += [half, remaining - half]
            else:
                widths.append(remaining)
            break
        widths.append(wpx)
        remaining -= wpx
    while len(widths) > 1 and widths[-1] < last_min:
        last = widths.pop()
        widths[-1] += last
    if widths[0] < first_min and len(widths) > 1:  # can only happen after merging from the end
        widths = [sum(widths)]
    return widths


def _split_rows(rng, d0: int, d1: int, front_low: bool, max_depth: int, wide: bool) -> list[tuple[int, int]]:
    """Rows of a strip that faces a corridor on one side; front row first.

    ``front_low`` means the corridor is at the low-y side (d0)."""
    depth = d1 - d0
    split = False
    if depth >= 2 * _MIN_ROOM_PX:
        if depth > max_depth:
            split = not (wide and depth <= _px(12.0) and rng.random() < 0.6)
        else:
            split = rng.random() < 0.12
    if not split:
        return [(d0, d1)]
    front = int(round(depth * rng.uniform(0.4, 0.65)))
    front = min(max(front, _MIN_ROOM_PX), depth - _MIN_ROOM_PX)
    if front_low:
        return [(d0, d0 + front), (d0 + front, d1)]
    return [(d1 - front, d1), (d0, d1 - front)]


def _strip_rooms(rng, lay: _Layout, band, x0: int, x1: int, max_depth: int):
    """Subdivide one strip [x0, x1) of a band into rooms; returns [(rect index, is_front)]."""
    y0, y1, fronts = band["y0"], band["y1"], band["fronts"]
    width = x1 - x0
    wide = width >= _px(7.0)
    out = []
    if len(fronts) == 2:  # faces a corridor above and below
        depth = y1 - y0
        hall = wide and depth <= _px(14.0) and rng.random() < 0.35
        if depth >= 2 * _MIN_ROOM_PX and not hall:
            cut = y0 + int(round(depth * rng.uniform(0.35, 0.65)))
            cut = min(max(cut, y0 + _MIN_ROOM_PX), y1 - _MIN_ROOM_PX)
            halves = [(y0, cut, True), (cut, y1, False)]
        else:
            halves = [(y0, y1, True)]
        rows = []
        for a, b, low in halves:
            if len(halves) == 1:
                rows.append(((a, b), True))
                continue
            parts = _split_rows(rng, a, b, low, max_depth, wide)
            rows += [(p, i == 0) for i, p in enumerate(parts)]
    else:
        front_low = fronts[0] == "low"
        parts = _split_rows(rng, y0, y1, front_low, max_depth, wide)
        rows = [(p, i == 0) for i, p in enumerate(parts)]
    for (a, b), is_front in rows:
        if not is_front and width >= 2 * _MIN_ROOM_PX and rng.random() < 0.25:
            cut = x0 + int(round(width * rng.uniform(0.35, 0.65)))
            cut = min(max(cut, x0 + _MIN_ROOM_PX), x1 - _MIN_ROOM_PX)
            out.append((lay.add(a, b, x0, cut, "room"), False))
            out.append((lay.add(a, b, cut, x1, "room"), False))
        else:
            out.append((lay.add(a, b, x0, x1, "room"), is_front))
    return out


def _place_verticals(rng, count, w, xa, xb, cwv, existing, mode):
    """Left edges of vertical corridors (width cwv) inside [xa, xb - cwv], gaps 0 or >= 3 m."""
    placed = list(existing)
    lo, hi = xa, xb - cwv
    if hi < lo:
        return placed
    for k in range(count):
        for _ in range(30):
            if mode == "ends":
                span = min(_px(6.0), hi - lo)
                if k == 0:
                    x = lo + int(rng.integers(0, span + 1))
                elif k == 1:
                    x = hi - int(rng.integers(0, span + 1))
                else:
                    x = int(rng.integers(lo, hi + 1))
            elif mode == "end":
                x = lo if rng.random() < 0.5 else hi
            else:
                a = lo + (hi - lo) // 5
                b = hi - (hi - lo) // 5
                x = int(rng.integers(a, max(a, b) + 1))
            # snap small gaps to the building ends
            if 0 < x < _MIN_PIECE_PX:
                x = 0 if lo == 0 else _MIN_PIECE_PX
            if 0 < w - (x + cwv) < _MIN_PIECE_PX:
                x = w - cwv if hi == w - cwv else w - cwv - _MIN_PIECE_PX
            if x < lo or x > hi:
                continue
            ok = True
            for e in placed:
                gap = x - (e + cwv) if x >= e else e - (x + cwv)
                if gap < _px(8.0):
                    ok = False
                    break
            if ok:
                placed.append(x)
                break
    return sorted(placed)


def _build_layout(rng, h: int, w: int) -> _Layout:
    lay = _Layout()
    H_m = h * RESOLUTION_M
    W_m = w * RESOLUTION_M
    p_office = rng.uniform(0.25, 0.65)
    p_large = rng.uniform(0.05, 0.25) * (1 - p_office) / 0.5
    p_large = min(p_large, 0.9 * (1 - p_office))
    style = np.array([p_office, 1 - p_office - p_large, p_large])
    max_depth = _px(rng.uniform(6.5, 10.0))
    cw = max(32, _px(rng.uniform(1.6, min(3.0, max(1.8, 0.15 * H_m)))))

    # ---- y-structure -------------------------------------------------------------------------
    single = H_m < 17.0 and rng.random() < 0.2
    if single:
        nh = 1
    elif H_m < 24.0:
        nh = 1
    elif H_m < 31.0:
        nh = 1 if rng.random() < 0.4 else 2
    else:
        nh = 2
    segs: list[tuple[str, int]] = []
    if single:
        if rng.random() < 0.5:
            segs = [("corr", cw), ("band", h - cw)]
        else:
            segs = [("band", h - cw), ("corr", cw)]
    elif nh == 1:
        avail = h - cw
        d0 = int(round(avail * rng.uniform(0.35, 0.65)))
        d0 = min(max(d0, _MIN_PIECE_PX), avail - _MIN_PIECE_PX)
        segs = [("band", d0), ("corr", cw), ("band", avail - d0)]
    else:
        avail = h - 2 * cw
        o0 = int(round(avail * rng.uniform(0.2, 0.32)))
        o2 = int(round(avail * rng.uniform(0.2, 0.32)))
        segs = [("band", o0), ("corr", cw), ("band", avail - o0 - o2), ("corr", cw), ("band", o2)]

    bands, corrs = [], []
    y = 0
    for kind, d in segs:
        if kind == "band":
            bands.append({"y0": y, "y1": y + d, "fronts": [], "verts": []})
        else:
            corrs.append({"y0": y, "y1": y + d})
        y += d
    for b in bands:
        for c in corrs:
            if c["y1"] == b["y0"]:
                b["fronts"].append("low")
            if c["y0"] == b["y1"]:
                b["fronts"].append("high")

    # ---- corridor x-extent and which band owns each corridor end ---------------------------
    xa = 0 if rng.random() < 0.5 else _px(rng.uniform(3.0, 7.0))
    xb = w if rng.random() < 0.5 else w - _px(rng.uniform(3.0, 7.0))
    for c in corrs:
        c["xa"], c["xb"] = xa, xb
        near = [i for i, b in enumerate(bands) if b["y1"] == c["y0"] or b["y0"] == c["y1"]]
        outer = [i for i in near if len(bands[i]["fronts"]) == 1]
        choices = outer if outer else near
        c["own_l"] = int(choices[rng.integers(len(choices))]) if xa > 0 else None
        c["own_r"] = int(choices[rng.integers(len(choices))]) if xb < w else None

    # ---- vertical corridors ------------------------------------------------------------------
    cwv = max(32, int(round(cw * rng.uniform(0.85, 1.1))))
    if nh == 2:
        mid = bands[1]
        r = rng.random()
        n_mid = 1 if r < 0.12 else 2 + int(rng.integers(0, 1 + int(W_m // 45)))
        mid["verts"] = _place_verticals(rng, n_mid, w, xa, xb, cwv, [], "ends")
        for b in (bands[0], bands[2]):
            if rng.random() < 0.3:
                b["verts"] = _place_verticals(rng, 1, w, xa, xb, cwv, [], "inner")
        lay.layout = "loop" if len(mid["verts"]) == 2 else ("H" if len(mid["verts"]) == 1 else "grid")
    else:
        probs = {"I": 0.35, "L": 0.2, "T": 0.2, "+": 0.1, "comb": 0.15}
        if single:
            probs = {"I": 0.5, "L": 0.2, "T": 0.3, "+": 0.0, "comb": 0.0}
        kinds = list(probs)
        p = np.array([probs[k] for k in kinds])
        kind = kinds[int(rng.choice(len(kinds), p=p / p.sum()))]
        if kind == "+" and len(bands) < 2:
            kind = "T"
        lay.layout = kind
        bi = int(rng.integers(len(bands)))
        if kind == "L":
            bands[bi]["verts"] = _place_verticals(rng, 1, w, xa, xb, cwv, [], "end")
        elif kind == "T":
            bands[bi]["verts"] = _place_verticals(rng, 1, w, xa, xb, cwv, [], "inner")
        elif kind == "+":
            v = _place_verticals(rng, 1, w, xa, xb, cwv, [], "inner")
            for b in bands:
                b["verts"] = list(v)
        elif kind == "comb":
            bands[bi]["verts"] = _place_verticals(rng, 2 + int(rng.integers(0, 2)), w, xa, xb, cwv, [], "inner")

    # ---- corridors ---------------------------------------------------------------------------
    for c in corrs:
        c["idx"] = lay.add(c["y0"], c["y1"], c["xa"], c["xb"], "corridor")
    for b in bands:
        for xv in b["verts"]:
            lay.add(b["y0"], b["y1"], xv, xv + cwv, "corridor")

    # ---- rooms -------------------------------------------------------------------------------
    strips_by_band = []
    for bi, b in enumerate(bands):
        first_min = max([xa for c in corrs if c["own_l"] == bi] + [0])
        last_min = max([w - xb for c in corrs if c["own_r"] == bi] + [0])
        edges = [0]
        for xv in b["verts"]:
            edges += [xv, xv + cwv]
        edges.append(w)
        strips = []   # per strip: dict(x0, x1, rooms=[(idx, front)], removable)
        for pi in range(0, len(edges), 2):
            px0, px1 = edges[pi], edges[pi + 1]
            if px1 - px0 <= 0:
                continue
            fm = first_min if px0 == 0 else 0
            lm = last_min if px1 == w else 0
            widths = _partition(rng, px1 - px0, style, fm, lm)
            x = px0
            for wi in widths:
                rooms = _strip_rooms(rng, lay, b, x, x + wi, max_depth)
                strips.append({"x0": x, "x1": x + wi, "rooms": rooms, "piece": (px0, px1)})
                x += wi
        strips_by_band.append(strips)

    # corridor end pieces join the front room of their owning band
    for c in corrs:
        for side, own in (("l", c["own_l"]), ("r", c["own_r"])):
            if own is None:
                continue
            xe = 0 if side == "l" else w - 1
            owner = None
            for strip in strips_by_band[own]:
                if strip["x0"] <= xe < strip["x1"]:
                    for idx, front in strip["rooms"]:
                        r = lay.rects[idx]
                        touches = r[1] == c["y0"] or r[0] == c["y1"]
                        if front and touches and r[2] <= xe < r[3]:
                            owner = idx
                    strip["owner"] = True
            if owner is None:  # should not happen; keep a corridor piece instead
                x0, x1 = (0, xa) if side == "l" else (xb, w)
                lay.add(c["y0"], c["y1"], x0, x1, "corridor")
                continue
            g = lay.rects[owner][5]
            x0, x1 = (0, xa) if side == "l" else (xb, w)
            lay.add(c["y0"], c["y1"], x0, x1, "room", group=g)
            lay.absorbed.add(g)

    # ---- lobbies: a front room opened to the corridor ---------------------------------------
    if rng.random() < 0.35:
        cands = []
        for bi, strips in enumerate(strips_by_band):
            for s in strips:
                if s.get("owner"):
                    continue
                if not (_px(4.0) <= s["x1"] - s["x0"] <= _px(12.0)):
                    continue
                for idx, front in s["rooms"]:
                    if front and lay.rects[idx][5] not in lay.absorbed:
                        cands.append(idx)
        if cands:
            idx = cands[int(rng.integers(len(cands)))]
            lay.rects[idx][4] = "lobby"
            lay.rects[idx][5] = _CORRIDOR

    # ---- corner notches in the outline --------------------------------------------------------
    if rng.random() < 0.35:
        outer_bands = [i for i, b in enumerate(bands) if b["y0"] == 0 or b["y1"] == h]
        corners = [(bi, end) for bi in outer_bands for end in (0, 1)]
        rng.shuffle(corners)
        for bi, end in corners[: 1 + int(rng.integers(0, 2))]:
            strips = strips_by_band[bi]
            edge = 0 if end == 0 else w
            piece = [s for s in strips if s["piece"][0 if end == 0 else 1] == edge]
            if end == 1:
                piece = piece[::-1]
            if len(piece) < 2:
                continue
            k = 1 + int(rng.integers(0, min(3, len(piece) - 1)))
            total = 0
            for s in piece[:k]:
                if s.get("owner") or any(lay.rects[i][4] == "lobby" for i, _ in s["rooms"]):
                    break
                total += s["x1"] - s["x0"]
                if total > 0.3 * w:
                    break
                for idx, _ in s["rooms"]:
                    lay.rects[idx][4] = "outside"
                    lay.rects[idx][5] = _OUTSIDE
    return lay


# ----------------------------------------------------------------------------------------------
# adjacency, doors
# ----------------------------------------------------------------------------------------------

def _segments(rects: np.ndarray):
    """Shared boundary segments between rectangles: (i, j, orient, line, s0, s1), i above/left of j."""
    y0, y1, x0, x1 = rects[:, 0], rects[:, 1], rects[:, 2], rects[:, 3]
    out = []
    # horizontal boundaries: i above j
    touch = y1[:, None] == y0[None, :]
    s0 = np.maximum(x0[:, None], x0[None, :])
    s1 = np.minimum(x1[:, None], x1[None, :])
    ii, jj = np.nonzero(touch & (s1 > s0))
    for i, j in zip(ii.tolist(), jj.tolist()):
        out.append((i, j, "h", int(y1[i]), int(s0[i, j]), int(s1[i, j])))
    touch = x1[:, None] == x0[None, :]
    s0 = np.maximum(y0[:, None], y0[None, :])
    s1 = np.minimum(y1[:, None], y1[None, :])
    ii, jj = np.nonzero(touch & (s1 > s0))
    for i, j in zip(ii.tolist(), jj.tolist()):
        out.append((i, j, "v", int(x1[i]), int(s0[i, j]), int(s1[i, j])))
    return out


class _Doors:
    def __init__(self, rng, clear: int) -> None:
        self.rng = rng
        self.clear = clear
        self.doors: list[tuple[str, int, int, int]] = []
        self.n_exterior = 0
        self.by_line: dict[tuple[str, int], list[tuple[int, int]]] = {}

    def capable(self, seg, dmin=_DOOR_MIN_PX) -> bool:
        return seg[5] - seg[4] >= 2 * self.clear + dmin

    def place(self, seg, lo: int, hi: int) -> bool:
        rng = self.rng
        _, _, orient, line, s0, s1 = seg
        room = (s1 - s0) - 2 * self.clear
        hi = min(hi, room)
        if hi < _DOOR_MIN_PX:
            return False
        lo = min(lo, hi)
        used = self.by_line.setdefault((orient, line), [])
        for _ in range(10):
            dw = int(rng.integers(lo, hi + 1))
            slack = room - dw
            r = rng.random()
            if r < 0.35:
                off = int(rng.integers(0, min(slack, 20) + 1))
            elif r < 0.7:
                off = slack - int(rng.integers(0, min(slack, 20) + 1))
            else:
                off = int(rng.integers(0, slack + 1))
            d0 = s0 + self.clear + off
            d1 = d0 + dw
            if any(d0 < u1 + 10 and u0 < d1 + 10 for u0, u1 in used):
                continue
            used.append((d0, d1))
            self.doors.append((orient, line, d0, d1))
            return True
        return False


def _place_doors(rng, lay: _Layout, h: int, w: int, clear: int, n_ext: int):
    """Returns the list of doors or None when some room cannot be connected."""
    virtual = [[-1, 0, 0, w], [h, h + 1, 0, w], [0, h, -1, 0], [0, h, w, w + 1]]
    coords = np.array([r[:4] for r in lay.rects] + virtual, dtype=np.int64)
    groups = [r[5] for r in lay.rects] + [_OUTSIDE] * 4
    pairs: dict[tuple[int, int], list] = {}
    for seg in _segments(coords):
        ga, gb = groups[seg[0]], groups[seg[1]]
        if ga == gb:
            continue
        key = (min(ga, gb), max(ga, gb))
        pairs.setdefault(key, []).append(seg)

    doors = _Doors(rng, clear)
    nbr: dict[int, set[int]] = {}
    for (ga, gb), segs in pairs.items():
        if _OUTSIDE in (ga, gb):
            continue
        if any(doors.capable(s) for s in segs):
            nbr.setdefault(ga, set()).add(gb)
            nbr.setdefault(gb, set()).add(ga)

    area: dict[int, int] = {}
    for r in lay.rects:
        if r[5] >= 2:
            area[r[5]] = area.get(r[5], 0) + (r[1] - r[0]) * (r[3] - r[2])
    rooms = sorted(area)
    order = [rooms[i] for i in rng.permutation(len(rooms))]

    def width_range(g):
        return (_DOOR_MIN_PX, 30) if area.get(g, 0) > _px(7.0) ** 2 else (_DOOR_MIN_PX, 24)

    def connect(ga, gb, lo, hi) -> bool:
        segs = [s for s in pairs[(min(ga, gb), max(ga, gb))] if doors.capable(s)]
        if not segs:
            return False
        for k in (rng.permutation(len(segs)) if len(segs) > 1 else [0]):
            if doors.place(segs[int(k)], lo, hi):
                return True
        return False

    connected = {_CORRIDOR}
    linked: set[tuple[int, int]] = set()
    for g in order:
        if _CORRIDOR in nbr.get(g, ()) and rng.random() < 0.9:
            if connect(g, _CORRIDOR, *width_range(g)):
                connected.add(g)
                linked.add((_CORRIDOR, g))
    changed = True
    while changed:
        changed = False
        for g in order:
            if g in connected:
                continue
            cands = sorted(n for n in nbr.get(g, ()) if n in connected)
            if not cands:
                continue
            if _CORRIDOR in cands:
                n = _CORRIDOR
            else:
                n = cands[int(rng.integers(len(cands)))]
            lo, hi = (_DOOR_MIN_PX, 22) if n != _CORRIDOR else width_range(g)
            if connect(g, n, lo, hi):
                connected.add(g)
                linked.add((min(g, n), max(g, n)))
                changed = True
    if len(connected) != len(rooms) + 1:
        return None

    # extra doors: second corridor door for big rooms, a few room-to-room doors
    for g in order:
        if (_CORRIDOR, g) in linked and area[g] > _px(6.0) * _px(7.0) and rng.random() < 0.5:
            segs = pairs[(_CORRIDOR, g)]
            if sum(s[5] - s[4] for s in segs) > _px(7.0):
                connect(g, _CORRIDOR, *width_range(g))
    for (ga, gb), segs in pairs.items():
        if ga < 2 or (ga, gb) in linked or gb not in nbr.get(ga, ()):
            continue
        if rng.random() < 0.1:
            connect(ga, gb, _DOOR_MIN_PX, 22)

    # exterior doors: prefer corridor ends
    if n_ext > 0:
        ext = [(k, s) for k, segs in pairs.items() if k[0] == _OUTSIDE and k[1] != _OUTSIDE
               for s in segs if doors.capable(s, 24)]
        corr_ext = [e for e in ext if e[0][1] == _CORRIDOR]
        room_ext = [e for e in ext if e[0][1] != _CORRIDOR]
        pool = [corr_ext[i] for i in rng.permutation(len(corr_ext))]
        pool += [room_ext[i] for i in rng.permutation(len(room_ext))]
        if corr_ext and room_ext and rng.random() < 0.3:
            pool.insert(0, pool.pop(len(corr_ext)))  # sometimes a room entrance first
        made = 0
        for _, s in pool:
            if made >= n_ext:
                break
            if doors.place(s, 24, _DOOR_MAX_PX):
                made += 1
        doors.n_exterior = made
    return doors.doors, doors.n_exterior


# ----------------------------------------------------------------------------------------------
# raster and checks
# ----------------------------------------------------------------------------------------------

def _rasterize(lay: _Layout, h: int, w: int, margin: int, t: int, t_ext: int, doors):
    # the outer wall straddles the building box; keep exactly ``margin`` px of outside beyond it
    pad_hi = margin + t_ext - t_ext // 2
    margin = margin + t_ext // 2
    H, W = h + margin + pad_hi, w + margin + pad_hi
    G = np.zeros((H, W), dtype=np.int32)
    L = np.zeros((H, W), dtype=np.int32)
    # labels: corridor rectangles (and lobbies) one each, rooms one per group
    label_of_group: dict[int, int] = {}
    rect_labels = []
    nxt = 1
    for r in lay.rects:
        kind, g = r[4], r[5]
        if kind in ("corridor", "lobby"):
            rect_labels.append(nxt)
            nxt += 1
    for r in lay.rects:
        if r[4] == "room" and r[5] not in label_of_group:
            label_of_group[r[5]] = nxt
            nxt += 1
    it = iter(rect_labels)
    for r in lay.rects:
        y0, y1, x0, x1, kind, g = r
        sl = (slice(y0 + margin, y1 + margin), slice(x0 + margin, x1 + margin))
        G[sl] = g
        if kind in ("corridor", "lobby"):
            L[sl] = next(it)
        elif kind == "room":
            L[sl] = label_of_group[g]
    n_labels = nxt - 1

    dv = G[1:, :] != G[:-1, :]
    dh = G[:, 1:] != G[:, :-1]
    ev = dv & ((G[1:, :] == 0) | (G[:-1, :] == 0))
    eh = dh & ((G[:, 1:] == 0) | (G[:, :-1] == 0))
    P_int = np.zeros((H, W), dtype=bool)
    P_ext = np.zeros((H, W), dtype=bool)
    P_int[1:, :] |= dv & ~ev
    P_int[:, 1:] |= dh & ~eh
    P_ext[1:, :] |= ev
    P_ext[:, 1:] |= eh
    wall0 = _dilate_square(P_int, t) | _dilate_square(P_ext, t_ext)
    wall = wall0.copy()
    k = max(t, t_ext) // 2 + 2
    for orient, line, d0, d1 in doors:
        if orient == "h":
            wall[margin + line - k: margin + line + k, margin + d0: margin + d1] = False
        else:
            wall[margin + d0: margin + d1, margin + line - k: margin + line + k] = False
    occ = np.where(wall, WALL_VALUE, FREE_VALUE).astype(np.uint8)
    valid = np.where(wall0, 0, L).astype(np.uint8)
    return occ, valid, G > 0, n_labels


def check_plan(occ_map: np.ndarray, valid_space: np.ndarray, inside: np.ndarray | None = None,
               closed: bool = True, robot_radius_px: int = _ROBOT_CLEAR_PX) -> list[str]:
    """Checks a plan; returns the problems found (empty list = fine).

    * labels only on free cells and every id 1..N present;
    * free space inside the building (``inside``, default: the filled building footprint) is one
      8-connected component;
    * after growing walls by a (2r+1)^2 square, one free component touches every room (doors and
      rooms are wide enough for a robot of radius r px);
    * if ``closed``: no 8-connected free path from a labelled cell to the image border.
    """
    problems: list[str] = []
    free = occ_map == FREE_VALUE
    wall = ~free
    n = int(valid_space.max())
    if n == 0:
        return ["no rooms"]
    if np.any(valid_space[wall] != 0):
        problems.append("labels on wall cells")
    present = np.bincount(valid_space.ravel(), minlength=n + 1)
    missing = np.nonzero(present[1:] == 0)[0] + 1
    if missing.size:
        problems.append(f"labels missing: {missing.tolist()[:10]}")
    if inside is None:
        inside = ndimage.binary_fill_holes(wall | (valid_space > 0))
    comp, nc = ndimage.label(free & inside, structure=_EIGHT)
    lab_comps = np.unique(comp[valid_space > 0])
    if lab_comps.size != 1 or lab_comps[0] == 0:
        problems.append(f"free space inside split into {lab_comps.size} parts")
    blocked = _dilate_square(wall, 2 * robot_radius_px + 1)
    comp, nc = ndimage.label(~blocked, structure=_EIGHT)
    rooms = valid_space > 0
    counts = np.bincount(comp[rooms], minlength=nc + 1)
    counts[0] = 0
    main = int(np.argmax(counts))
    reach = np.unique(valid_space[(comp == main) & rooms])
    if reach.size != n:
        unreachable = sorted(set(range(1, n + 1)) - set(reach.tolist()))
        problems.append(f"rooms not reachable by the robot: {unreachable[:10]}")
    if closed:
        comp, nc = ndimage.label(free, structure=_EIGHT)
        border = np.unique(np.concatenate([comp[0], comp[-1], comp[:, 0], comp[:, -1]]))
        border = border[border > 0]
        if np.any(np.isin(comp[rooms], border)):
            problems.append("building open to the outside")
    return problems


# ----------------------------------------------------------------------------------------------
# public API
# ----------------------------------------------------------------------------------------------

def generate_floor_plan(seed: int, height_m: float | None = None, width_m: float | None = None,
                        map_id: str | None = None, exterior_doors: int | None = None,
                        margin_m: float | None = None) -> GeneratedPlan:
    """Generates one KTH-like floor plan.

    Args:
        seed: the plan is a pure function of (seed, sizes, exterior_doors, margin_m): the same
            values give byte-identical arrays.
        height_m, width_m: building size in metres (extent of the labelled rooms, ~= the inner
            faces of the outer walls). None: drawn from the seed within 13-45 m x 40-135 m (the
            draws are made either way, so passing the drawn value gives the same plan).
        map_id: defaults to ``f"gen_{seed:05d}"``.
        exterior_doors: number of doors in the outer wall (None: drawn 0-2). With 0 the
            building is closed.
        margin_m: band of outside space around the building (None: drawn 1-3 m).

    Returns:
        GeneratedPlan with occ_map / valid_space in MapEx format at 0.05 m/px.
    """
    rng = np.random.default_rng(seed)
    h_draw = rng.uniform(*HEIGHT_RANGE_M)
    w_draw = rng.uniform(max(WIDTH_RANGE_M[0], h_draw), WIDTH_RANGE_M[1])
    n_ext_draw = int(rng.integers(0, 3))
    margin_draw = rng.uniform(1.0, 3.0)
    t = int(rng.integers(3, 6))
    t_ext = int(min(6, t + rng.integers(0, 3)))
    height_m = float(h_draw if height_m is None else height_m)
    width_m = float(w_draw if width_m is None else width_m)
    n_ext = n_ext_draw if exterior_doors is None else int(exterior_doors)
    margin_m = float(margin_draw if margin_m is None else margin_m)
    if height_m < 8.0 or width_m < 8.0:
        raise ValueError(f"building too small: {height_m} x {width_m} m (min 8 m a side)")
    if height_m > 200.0 or width_m > 400.0:
        raise ValueError(f"building too large: {height_m} x {width_m} m")
    if not 0 <= n_ext <= 4:
        raise ValueError(f"exterior_doors must be 0..4, got {exterior_doors}")
    if margin_m < 0.5:
        raise ValueError("margin_m must be >= 0.5 m")
    if map_id is None:
        map_id = f"gen_{seed:05d}"
    transpose = height_m > width_m   # corridors run along the long side
    if transpose:
        height_m, width_m = width_m, height_m
    h = _px(height_m) + t_ext
    w = _px(width_m) + t_ext
    margin = _px(margin_m)
    clear = (max(t, t_ext) + 1) // 2 + 3

    last_problems: list[str] = []
    for attempt in range(_MAX_ATTEMPTS):
        lay = _build_layout(rng, h, w)
        # cap the label count: merge neighbouring rooms; also a few L-shaped/merged rooms
        _merge_rooms(rng, lay, h, w)
        placed = _place_doors(rng, lay, h, w, clear, n_ext)
        if placed is None:
            last_problems = ["a room could not be connected"]
            continue
        doors, n_ext_made = placed
        occ, valid, inside, n_labels = _rasterize(lay, h, w, margin, t, t_ext, doors)
        if transpose:
            occ, valid, inside = occ.T.copy(), valid.T.copy(), inside.T.copy()
        last_problems = check_plan(occ, valid, inside | (occ == 0), closed=(n_ext_made == 0))
        if not last_problems:
            n_rooms = sum(1 for r in lay.rects if r[4] == "room")
            info = {
                "seed": seed, "attempts": attempt + 1, "layout": lay.layout,
                "height_m": height_m if not transpose else width_m,
                "width_m": width_m if not transpose else height_m,
                "wall_px": t, "exterior_wall_px": t_ext, "margin_px": margin,
                "exterior_doors": n_ext_made, "n_labels": n_labels, "n_doors": len(doors),
                "n_room_rects": n_rooms,
            }
            return GeneratedPlan(map_id=map_id, occ_map=occ, valid_space=valid, info=info)
    raise RuntimeError(f"could not generate a valid plan for seed {seed}: {last_problems}")


def _merge_rooms(rng, lay: _Layout, h: int, w: int) -> None:
    """Merges neighbouring rooms: a few for variety (L-shaped / deeper rooms), and as many as
    needed to keep the label count <= 255."""
    def n_labels():
        corr = sum(1 for r in lay.rects if r[4] in ("corridor", "lobby"))
        rooms = {r[5] for r in lay.rects if r[4] == "room"}
        return corr + len(rooms)

    def room_pairs():
        idx = [i for i, r in enumerate(lay.rects) if r[4] == "room"]
        coords = np.array([lay.rects[i][:4] for i in idx], dtype=np.int64)
        out = []
        for a, b, orient, line, s0, s1 in _segments(coords):
            ga, gb = lay.rects[idx[a]][5], lay.rects[idx[b]][5]
            if ga != gb and s1 - s0 >= _MIN_ROOM_PX and ga not in lay.absorbed and gb not in lay.absorbed:
                out.append((ga, gb))
        return out

    def merge(ga, gb):
        for r in lay.rects:
            if r[5] == gb:
                r[5] = ga

    n_var = int(rng.integers(0, 4))
    if n_var:
        pairs = room_pairs()
        for k in rng.permutation(len(pairs))[:n_var]:
            ga, gb = pairs[int(k)]
            merge(ga, gb)
    while n_labels() > MAX_LABELS:
        pairs = room_pairs()
        if not pairs:
            break
        excess = n_labels() - MAX_LABELS
        seen: set[int] = set()
        for k in rng.permutation(len(pairs)):
            ga, gb = pairs[int(k)]
            if ga in seen or gb in seen:
                continue
            merge(ga, gb)
            seen.update((ga, gb))
            excess -= 1
            if excess <= 0:
                break


def _colours(n: int) -> np.ndarray:
    rng = np.random.default_rng(12345)
    c = rng.uniform(0.3, 0.9, size=(max(n, 1) + 1, 3))
    c[0] = 1.0
    return c


def write_mapex(plan: GeneratedPlan, out_dir: str | os.PathLike) -> pathlib.Path:
    """Writes ``out_dir/<map_id>/{occ_map.npy, valid_space.npy, <map_id>_visualization.png}``.

    Returns the map folder."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    folder = pathlib.Path(out_dir) / plan.map_id
    folder.mkdir(parents=True, exist_ok=True)
    np.save(folder / "occ_map.npy", np.ascontiguousarray(plan.occ_map, dtype=np.uint8))
    np.save(folder / "valid_space.npy", np.ascontiguousarray(plan.valid_space, dtype=np.uint8))

    occ, valid = plan.occ_map, plan.valid_space
    # about one image pixel per displayed pixel; walls are grown first so that none vanish
    step = max(1, int(np.ceil(max(occ.shape[1] / 360, occ.shape[0] / 240))))
    wall_s = (_dilate_square(occ == WALL_VALUE, step)[::step, ::step]) if step > 1 else occ == WALL_VALUE
    val_s = valid[::step, ::step]
    col = _colours(int(valid.max()) if valid.size else 0)
    space = col[val_s]
    overlay = space.copy()
    overlay[wall_s] = 0.0
    ratio = occ.shape[0] / occ.shape[1]
    fig = Figure(figsize=(15, max(1.2, 5 * ratio + 0.6)), dpi=72)
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, 3)
    for ax, img, title in zip(axes, (space, np.where(wall_s, 0, 254).astype(np.uint8), overlay),
                              ("Space Visualization", "Occupancy Map", "Overlay Map")):
        if img.ndim == 2:
            ax.imshow(img, cmap="gray", vmin=0, vmax=254, interpolation="nearest")
        else:
            ax.imshow(img, interpolation="nearest")
        ax.set_title(title)
        ax.axis("off")
    fig.tight_layout()
    fig.savefig(folder / f"{plan.map_id}_visualization.png")
    return folder


def generate_dataset(out_dir: str | os.PathLike, n: int, seed: int = 0, **kwargs) -> list[pathlib.Path]:
    """Generates and writes ``n`` plans with seeds ``seed, seed+1, ..., seed+n-1``.

    Plan i is ``generate_floor_plan(seed + i, **kwargs)`` (map_id ``gen_<seed+i>``), so any plan
    can be regenerated alone; use disjoint seed ranges for disjoint data sets.
    Returns the map folders in order."""
    if n < 0:
        raise ValueError("n must be >= 0")
    kwargs = dict(kwargs)
    if "map_id" in kwargs:
        raise TypeError("generate_dataset names the maps itself; map_id is not accepted")
    return [write_mapex(generate_floor_plan(seed + i, **kwargs), out_dir) for i in range(n)]
