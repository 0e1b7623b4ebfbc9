"""Drawing of the playable study screen (the browser side of :class:`mapexrl.user_study.StudyApp`).

Plain functions from arrays to HTML: each map is a PNG raster (cells resampled to screen
pixels) under an SVG overlay (the robot's path, the start, the robot and the numbered frontiers),
so that the browser does the hover highlight itself (CSS, no round trip to the kernel) and a click
names the frontier it hit (the element ids, read by ipyevents). Sizes are in screen pixels;
map coordinates are ``[row, col]`` cells, drawn with x = col and y = row.

* :func:`fit_layout`: the map size and arrangement (side by side or stacked) that fit a screen
  (1280 x 720 by default) with the status bar above and the number buttons below.
* :func:`place_labels`: label boxes beside their points without overlapping each other, the
  other markers or the image border, preferring free space to walls.
* :func:`map_html`: one map panel (raster, path, robot, frontiers, their labels and tooltips).
"""
from __future__ import annotations

import base64
import io
from dataclasses import dataclass

import numpy as np

from .grid import FREE, OCCUPIED, UNKNOWN

#: the screen the study is laid out for (px)
SCREEN = (1280, 720)
#: what JupyterLab takes around a notebook output at that size: side bar, prompt, padding and
#: scroll bar across; menu, tab bar, toolbar, status bar and cell padding down (px, measured in
#: Chromium with tests/test_study_browser.py)
CHROME = (180, 150)
#: the app's own rows above and below the maps: status bar, map titles, number buttons (px)
APP_ROWS_H = 175
GAP = 12
#: frontier labels: font size (px, bold), badge padding and marker radius
LABEL_PX = 13
BADGE_PAD = 3
DOT_R = 6
HIT_R = 14
#: colours (RGB): the observed map's classes, candidate frontier cells, path, start, robot
FREE_RGB, UNKNOWN_RGB, WALL_RGB = (255, 255, 255), (165, 165, 165), (0, 0, 0)
FRONTIER_RGB = (255, 140, 0)
PATH_COLOUR, START_COLOUR, ROBOT_COLOUR = "#1565c0", "#d50000", "#1565c0"
BADGE_EDGE = "#b34700"


@dataclass(frozen=True)
class Layout:
    """Screen size of the maps: ``scale`` px per cell, each map ``width`` x ``height`` px,
    the two maps side by side or stacked (predicted above observed)."""

    scale: float
    width: int
    height: int
    side_by_side: bool


def fit_layout(shape: tuple[int, int], screen: tuple[int, int] = SCREEN) -> Layout:
    """The larger of the two arrangements of two ``shape`` maps that fits ``screen``."""
    h, w = shape
    avail_w = screen[0] - CHROME[0]
    avail_h = screen[1] - CHROME[1] - APP_ROWS_H
    side = min((avail_w - GAP) / 2 / w, avail_h / h)
    stacked = min(avail_w / w, (avail_h - GAP - 24) / 2 / h)  # 24: the second map's title
    scale = max(side, stacked)
    return Layout(scale, max(1, int(round(w * scale))), max(1, int(round(h * scale))),
                  side >= stacked)


# --- rasters --------------------------------------------------------------------------------
def observed_rgb(observed: np.ndarray, frontier_cells: np.ndarray | None = None) -> np.ndarray:
    """uint8 [H, W, 3]: free white, unknown grey, walls black, ``frontier_cells`` orange."""
    img = np.empty(observed.shape + (3,), np.uint8)
    img[observed == FREE] = FREE_RGB
    img[observed == UNKNOWN] = UNKNOWN_RGB
    img[observed == OCCUPIED] = WALL_RGB
    if frontier_cells is not None:
        img[frontier_cells] = FRONTIER_RGB
    return img


def mean_rgb(mean: np.ndarray) -> np.ndarray:
    """uint8 [H, W, 3] of a predicted mean map: white free, black wall, grey in between."""
    g = np.clip(255.0 * (1.0 - mean), 0, 255).astype(np.uint8)
    return np.repeat(g[:, :, None], 3, axis=2)


def png_data_uri(rgb: np.ndarray, size: tuple[int, int]) -> str:
    """``rgb`` resampled to ``size`` = (width, height) px as a PNG data URI. Down-scaling
    averages (a one-cell wall stays visible as grey), up-scaling repeats cells."""
    from PIL import Image
    img = Image.fromarray(rgb)
    if img.size != size:
        img = img.resize(size, Image.Resampling.BOX if size[0] < img.size[0] else
                         Image.Resampling.NEAREST)
    buf = io.BytesIO()
    img.save(buf, format="PNG", compress_level=1)
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


# --- labels ---------------------------------------------------------------------------------
def badge_size(text: str) -> tuple[float, float]:
    """(width, height) px of a label badge (bold digits are about 0.62 em wide)."""
    return len(text) * 0.62 * LABEL_PX + 2 * BADGE_PAD + 2, LABEL_PX + 2 * BADGE_PAD


def _overlap(a, b) -> float:
    """Overlap area of boxes (x0, y0, x1, y1)."""
    return max(0.0, min(a[2], b[2]) - max(a[0], b[0])) * max(0.0, min(a[3], b[3]) - max(a[1], b[1]))


def place_labels(points: np.ndarray, sizes, width: int, height: int,
                 walls: np.ndarray | None = None) -> list[tuple[float, float, float, float]]:
    """A box (x0, y0, x1, y1) per point for its label: greedy, in order, the first free spot on
    rings of 8 directions around the point (nearer rings first) that lies inside the image and
    overlaps no earlier box and no marker of another point; among the free spots of a ring the
    one over the fewest wall pixels (``walls``: bool [height, width] px). Where every spot of
    every ring collides, the least-overlapping one.

    Args:
        points: [K, 2] (x, y) px.
        sizes: K (width, height) px.
    """
    dirs = [(1, -1), (1, 1), (-1, -1), (-1, 1), (1, 0), (-1, 0), (0, -1), (0, 1)]
    markers = [(x - DOT_R - 1, y - DOT_R - 1, x + DOT_R + 1, y + DOT_R + 1) for x, y in points]
    boxes: list[tuple[float, float, float, float]] = []
    for k, ((x, y), (bw, bh)) in enumerate(zip(points, sizes)):
        best, best_cost = None, np.inf
        for ring in (1.0, 1.9, 2.9, 4.0):
            free = []
            for dx, dy in dirs:
                cx = x + dx * (DOT_R + 2 + bw / 2) * ring
                cy = y + dy * (DOT_R + 2 + bh / 2) * ring
                box = (cx - bw / 2, cy - bh / 2, cx + bw / 2, cy + bh / 2)
                if box[0] < 0 or box[1] < 0 or box[2] > width or box[3] > height:
                    continue
                clash = (sum(_overlap(box, b) for b in boxes)
                         + sum(_overlap(box, m) for j, m in enumerate(markers) if j != k))
                on_wall = 0.0
                if walls is not None:
                    on_wall = float(walls[int(box[1]):int(np.ceil(box[3])),
                                          int(box[0]):int(np.ceil(box[2]))].mean())
                if clash == 0:
                    free.append((on_wall, box))
                elif clash * 1e3 + ring < best_cost:
                    best, best_cost = box, clash * 1e3 + ring
            if free:
                best = min(free, key=lambda t: t[0])[1]
                break
        if best is None:  # the image is smaller than a badge: centre it on the point
            best = (x - bw / 2, y - bh / 2, x + bw / 2, y + bh / 2)
        boxes.append(best)
    return boxes


# --- panels ---------------------------------------------------------------------------------
def _xy(cells: np.ndarray, scale: float) -> np.ndarray:
    """Pixel centres (x, y) of [N, 2] (row, col) cells."""
    cells = np.asarray(cells, dtype=float).reshape(-1, 2)
    return np.stack([(cells[:, 1] + 0.5) * scale, (cells[:, 0] + 0.5) * scale], axis=1)


def map_html(rgb: np.ndarray, layout: Layout, trajectory=None, frontiers=None, tooltips=None,
             id_prefix: str = "", css_class: str = "") -> str:
    """One map panel: the raster, the path (blue), the start (red dot), the robot (blue
    triangle) and, when given, the frontiers ([K, 2] cells) as orange dots with numbered badges
    1..K, each a group with element ids ``{id_prefix}-{k}-dot|hit|badge|num`` (k from 0) and a
    tooltip. Walls under a badge are avoided using the dark pixels of ``rgb``."""
    w, h, s = layout.width, layout.height, layout.scale
    # the panel shrinks with a narrower notebook (the file browser open): the labels with it
    parts = [f'<div class="mx-map {css_class}" style="width:100%;max-width:{w}px">',
             f'<svg width="{w}" height="{h}" viewBox="0 0 {w} {h}" xmlns="http://www.w3.org/2000/svg" '
             f'style="display:block;width:100%;height:auto">',
             f'<image href="{png_data_uri(rgb, (w, h))}" x="0" y="0" width="{w}" height="{h}" '
             f'preserveAspectRatio="none"/>']
    if trajectory is not None and len(trajectory):
        t = _xy(trajectory, s)
        pts = " ".join(f"{x:.1f},{y:.1f}" for x, y in t)
        parts.append(f'<polyline class="mx-path" points="{pts}" fill="none" stroke="{PATH_COLOUR}" '
                     f'stroke-width="2" stroke-linejoin="round" opacity="0.9"/>')
        x0, y0 = t[0]
        parts.append(f'<circle class="mx-start" cx="{x0:.1f}" cy="{y0:.1f}" r="5" fill="{START_COLOUR}" '
                     f'stroke="white" stroke-width="1.5"/>')
        x1, y1 = t[-1]
        parts.append(f'<polygon class="mx-robot" points="{x1:.1f},{y1 - 8:.1f} {x1 - 7:.1f},{y1 + 6:.1f} '
                     f'{x1 + 7:.1f},{y1 + 6:.1f}" fill="{ROBOT_COLOUR}" stroke="white" stroke-width="1.5"/>')
    if frontiers is not None and len(frontiers):
        pts = _xy(frontiers, s)
        texts = [str(k + 1) for k in range(len(pts))]
        sizes = [badge_size(t) for t in texts]
        walls = _dark_pixels(rgb, layout)
        boxes = place_labels(pts, sizes, w, h, walls)
        # two layers: the generous hit circles and leader lines under every dot and badge, so
        # that one frontier's hit area never covers another's dot or number
        for k, ((x, y), box) in enumerate(zip(pts, boxes)):
            bx, by = (box[0] + box[2]) / 2, (box[1] + box[3]) / 2
            parts.append(
                f'<g class="mx-fr mx-f{k}"><line x1="{x:.1f}" y1="{y:.1f}" x2="{bx:.1f}" y2="{by:.1f}" '
                f'stroke="{BADGE_EDGE}" stroke-width="1.5" pointer-events="none"/>'
                f'<circle id="{id_prefix}-{k}-hit" cx="{x:.1f}" cy="{y:.1f}" r="{HIT_R}" '
                f'fill="transparent"/></g>')
        for k, ((x, y), box, text) in enumerate(zip(pts, boxes, texts)):
            i = f"{id_prefix}-{k}"
            bx, by = (box[0] + box[2]) / 2, (box[1] + box[3]) / 2
            tip = tooltips[k] if tooltips is not None else f"frontier {text}"
            parts.append(
                f'<g class="mx-fr mx-f{k}" data-frontier="{k}"><title>{tip}</title>'
                f'<circle id="{i}-dot" class="mx-dot" cx="{x:.1f}" cy="{y:.1f}" r="{DOT_R}" '
                f'fill="rgb{FRONTIER_RGB}" stroke="black" stroke-width="1.5"/>'
                f'<rect id="{i}-badge" class="mx-badge" x="{box[0]:.1f}" y="{box[1]:.1f}" '
                f'width="{box[2] - box[0]:.1f}" height="{box[3] - box[1]:.1f}" rx="3" fill="white" '
                f'stroke="{BADGE_EDGE}" stroke-width="2"/>'
                f'<text id="{i}-num" class="mx-num" x="{bx:.1f}" y="{by:.1f}" text-anchor="middle" '
                f'dominant-baseline="central" font-size="{LABEL_PX}px" font-weight="bold" '
                f'font-family="sans-serif" fill="black">{text}</text></g>')
    parts.append("</svg></div>")
    return "".join(parts)


def _dark_pixels(rgb: np.ndarray, layout: Layout) -> np.ndarray:
    """bool [height, width] px: where the resampled map is a wall (nearest cell)."""
    rows = np.minimum((np.arange(layout.height) / layout.scale).astype(int), rgb.shape[0] - 1)
    cols = np.minimum((np.arange(layout.width) / layout.scale).astype(int), rgb.shape[1] - 1)
    return rgb[rows][:, cols, 0] < 60


def legend_html() -> str:
    """The symbols of the observed map, in one line."""
    def swatch(svg: str) -> str:
        return f'<svg width="16" height="16" viewBox="0 0 16 16" style="vertical-align:middle">{svg}</svg>'
    items = [
        (swatch(f'<circle cx="8" cy="8" r="5" fill="{START_COLOUR}"/>'), "start"),
        (swatch(f'<polygon points="8,1 1,14 15,14" fill="{ROBOT_COLOUR}"/>'), "robot"),
        (swatch(f'<line x1="1" y1="8" x2="15" y2="8" stroke="{PATH_COLOUR}" stroke-width="2.5"/>'), "path"),
        (swatch(f'<circle cx="8" cy="8" r="5" fill="rgb{FRONTIER_RGB}" stroke="black"/>'),
         "frontier you can choose"),
        (swatch('<rect x="1" y="3" width="14" height="10" fill="rgb%s" stroke="#777"/>' % (UNKNOWN_RGB,)),
         "not seen yet"),
        (swatch('<rect x="1" y="3" width="14" height="10" fill="black"/>'), "wall"),
    ]
    return '<span class="mx-legend">' + " &nbsp; ".join(
        f'<span style="white-space:nowrap">{s} {t}</span>' for s, t in items) + "</span>"


def style_css(scope: str, n_frontiers: int) -> str:
    """The app's CSS, scoped to the class ``scope``: hover highlight of a frontier on the map
    and from its number button, the busy and finished looks."""
    rules = [
        f".{scope} .mx-fr {{ cursor: pointer; }}",
        f".{scope}.mx-busy .mx-obs {{ opacity: 0.55; cursor: progress; }}",
        f".{scope}.mx-busy .mx-fr {{ pointer-events: none; }}",
        f".{scope} .mx-map {{ box-shadow: 0 0 0 1px #888; }}",
        f".{scope} .mx-maps, .{scope} .mx-top {{ gap: {GAP}px; }}",
        f".{scope} .mx-cap {{ font-size: 13px; font-weight: 600; margin: 2px 0; }}",
        f".{scope} .mx-legend {{ font-size: 12px; font-weight: normal; }}",
        f".{scope} .mx-stop button, .{scope} button.mx-stop {{ border: 1px solid #b71c1c; color: #b71c1c; "
        f"background: white; }}",
        f"@keyframes mx-spin {{ to {{ transform: rotate(360deg); }} }}",
        f".{scope} .mx-spinner {{ display: inline-block; width: 12px; height: 12px; border: 2px solid #1565c0; "
        f"border-top-color: transparent; border-radius: 50%; animation: mx-spin 0.8s linear infinite; "
        f"vertical-align: middle; }}",
    ]
    for k in range(n_frontiers):  # the pointer on the frontier's dot, number or button
        on = f".{scope}:has(.mx-f{k}:hover, .mx-b{k}:hover) .mx-f{k}"
        rules.append(f"{on} .mx-badge {{ fill: #ffe14d; stroke: black; stroke-width: 2.5; }}")
        rules.append(f"{on} .mx-dot {{ r: 9px; stroke: {PATH_COLOUR}; stroke-width: 3; }}")
    return "<style>" + "\n".join(rules) + "</style>"
