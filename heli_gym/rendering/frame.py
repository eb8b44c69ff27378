"""One frame of the helicopter visualisation (report §3.4, Figure 9), drawn headless with Pillow.

The frame has three parts:

* **Scene** (top left): a perspective view of the world NED frame. Three black lines through the origin
  are the world axes, labelled N, E and D at their positive ends (D points down the screen); a light grid
  lies on the D = 0 plane. The helicopter (fuselage with a windscreen on the nose, rotor disc, tail boom
  and fin, skids) is drawn in its current attitude at its position, with its body axes x (forward, red),
  y (right, green) and z (down, blue). A dashed line drops from the helicopter to the D = 0 plane, and an
  orange arrow shows the world velocity as the distance flown in one second. The view zooms out when the
  helicopter is far from the origin; the helicopter keeps its on-screen size (it is a symbol, not to scale).
  The camera looks at the origin from the west-south-west (azimuth 240°), 22° above the horizon, so a
  helicopter facing north is seen from its left side with the nose to the left.
* **Gauges** (bottom): four dials for aileron (a0), elevator (a1), rudder (a2) and collective (a3); the
  needle shows the value in [-1, 1], the top of the dial is 0.
* **Cost bar** (right): the immediate cost (``-reward``) on a log scale from 1e-3 to 1e7, with the number
  written above it. The upper end covers the largest crash penalty, P·5999 ≈ 1.05e7 (spec §6).

:func:`draw_frame` is a pure function of its arguments: the same input gives the same pixels.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from heli_gym.rendering.geometry import Camera, HelicopterModel, build_helicopter_model, quat_to_matrix

if TYPE_CHECKING:
    from PIL import ImageDraw

__all__ = ["draw_frame", "cost_fraction", "scene_extent", "CONTROL_NAMES", "COST_LOG10_RANGE"]

#: Gauge labels, in action order (spec §3).
CONTROL_NAMES = ("aileron", "elevator", "rudder", "collective")
#: The cost bar's scale: log10 of the costs at its bottom and top.
COST_LOG10_RANGE = (-3.0, 7.0)
#: Smallest half-extent of the scene (m); it grows when the helicopter moves farther out.
MIN_EXTENT = 2.0
#: The half-extent changes in steps of this size (m), so the zoom jumps rather than drifts and the
#: static part of the frame can be reused.
EXTENT_STEP = 0.5
#: Fuselage length of the drawn helicopter, as a fraction of the scene's half-extent.
MODEL_SIZE = 0.5
#: The velocity arrow shows the distance flown in this time (s).
VELOCITY_ARROW_TIME = 1.0
#: Frames are drawn this many times larger and then reduced, which smooths the edges.
SUPERSAMPLE = 2

_INSTALL_HINT = 'pip install "sb3-pilco[render]"'
_BACKGROUND = (250, 250, 250)
_PANEL = (236, 238, 241)
_INK = (25, 25, 25)
_GRID = (222, 224, 228)
_BODY_AXIS_COLOURS = ((215, 35, 35), (30, 150, 45), (35, 70, 215))
_BODY_COLOUR = np.array([105.0, 150.0, 210.0])
_NOSE_COLOUR = np.array([150.0, 205.0, 235.0])
_VELOCITY_COLOUR = (235, 125, 0)
_CAMERA_AZIMUTH = np.deg2rad(240.0)
_CAMERA_ELEVATION = np.deg2rad(22.0)


def _require_pil() -> tuple[Any, Any, Any]:
    """Import Pillow, or explain how to install the rendering extra.

    :return: the modules ``(PIL.Image, PIL.ImageDraw, PIL.ImageFont)``.
    :raises gymnasium.error.DependencyNotInstalled: if Pillow is not installed.
    """
    try:
        from PIL import Image, ImageDraw, ImageFont
    except ImportError as e:
        from gymnasium.error import DependencyNotInstalled

        raise DependencyNotInstalled(
            f"Rendering the helicopter needs Pillow, which is not installed; run `{_INSTALL_HINT}`."
        ) from e
    return Image, ImageDraw, ImageFont


@functools.lru_cache(maxsize=16)
def _font(size: int) -> Any:
    """Pillow's built-in font at a pixel size (the bitmap default font where FreeType is missing).

    :param size: font size in pixels.
    :return: a Pillow font.
    """
    _, _, image_font = _require_pil()
    try:
        return image_font.load_default(size=size)
    except (TypeError, ImportError, OSError):
        return image_font.load_default()


@functools.lru_cache(maxsize=512)
def _text_box(text: str, font: Any) -> tuple[int, int, int, int]:
    """Bounding box of a text drawn at the origin (cached: the labels repeat every frame).

    :param text: the text.
    :param font: a Pillow font.
    :return: ``(left, top, right, bottom)`` in pixels.
    """
    left, top, right, bottom = font.getbbox(text)
    return int(left), int(top), int(right), int(bottom)


@dataclass(frozen=True)
class _Layout:
    """Pixel boxes of the frame's parts, ``(left, top, right, bottom)``, and the text sizes."""

    scene: tuple[float, float, float, float]
    gauges: tuple[float, float, float, float]
    cost: tuple[float, float, float, float]
    unit: float
    font_size: int
    small_font_size: int


def _layout(width: int, height: int) -> _Layout:
    """Split a ``width x height`` image into scene, gauge panel and cost column.

    :param width: image width in pixels.
    :param height: image height in pixels.
    :return: the layout.
    """
    unit = min(width, height) / 480.0
    cost_w = max(0.14 * width, 40.0 * unit)
    gauge_h = max(0.24 * height, 70.0 * unit)
    return _Layout(
        scene=(0.0, 0.0, width - cost_w, height - gauge_h),
        gauges=(0.0, height - gauge_h, width - cost_w, float(height)),
        cost=(width - cost_w, 0.0, float(width), float(height)),
        unit=unit,
        font_size=max(8, round(13 * unit)),
        small_font_size=max(7, round(11 * unit)),
    )


def _text(
    draw: ImageDraw.ImageDraw,
    xy: tuple[float, float],
    text: str,
    font: Any,
    fill: tuple[int, ...] = _INK,
    anchor: str = "mm",
) -> None:
    """Draw text aligned on a point; works with bitmap fonts too (Pillow's ``anchor`` needs FreeType).

    :param draw: the drawing context.
    :param xy: the anchor point in pixels.
    :param text: the text.
    :param font: a Pillow font.
    :param fill: text colour.
    :param anchor: two letters, horizontal ``l``/``m``/``r`` then vertical ``t``/``m``/``b``.
    """
    left, top, right, bottom = _text_box(text, font)
    fx = {"l": 0.0, "m": 0.5, "r": 1.0}[anchor[0]]
    fy = {"t": 0.0, "m": 0.5, "b": 1.0}[anchor[1]]
    x = xy[0] - fx * (right - left) - left
    y = xy[1] - fy * (bottom - top) - top
    draw.text((x, y), text, font=font, fill=fill)


def _as_vector(value: Any, size: int, name: str) -> np.ndarray:
    """Convert an argument to a finite float64 vector of a given size.

    :param value: array-like input.
    :param size: required number of entries.
    :param name: argument name, for the error message.
    :return: the vector, with NaN replaced by 0 and infinities by ±1e6.
    :raises ValueError: if the size is wrong.
    """
    vec = np.asarray(value, dtype=np.float64).reshape(-1)
    if vec.shape != (size,):
        raise ValueError(f"{name} must have {size} entries, got shape {np.shape(value)}.")
    return np.nan_to_num(vec, nan=0.0, posinf=1e6, neginf=-1e6)


def scene_extent(world_pos: np.ndarray) -> float:
    """Half-extent of the scene for a helicopter position.

    It is at least :data:`MIN_EXTENT` and grows with the distance from the origin in steps of
    :data:`EXTENT_STEP`.

    :param world_pos: helicopter position, NED ``[3]`` (m).
    :return: the half-extent (m); also the length of each world half-axis.
    """
    needed = 1.25 * float(np.linalg.norm(world_pos)) + 0.6
    return float(max(MIN_EXTENT, EXTENT_STEP * np.ceil(needed / EXTENT_STEP)))


def _scene_camera_for_extent(extent: float, box: tuple[float, float, float, float]) -> Camera:
    """The camera: looks at the origin and frames a sphere of radius ``extent`` in the scene box.

    :param extent: half-extent of the scene (m).
    :param box: scene box in pixels.
    :return: the camera.
    """
    left, top, right, bottom = box
    distance = 4.0 * extent
    half_pixels = 0.46 * min(right - left, bottom - top)
    return Camera(
        target=np.zeros(3),
        azimuth=float(_CAMERA_AZIMUTH),
        elevation=float(_CAMERA_ELEVATION),
        distance=distance,
        focal=half_pixels * distance / extent,
        center=(0.5 * (left + right), top + 0.53 * (bottom - top)),
    )


def _points(camera: Camera, pts: np.ndarray) -> list[tuple[float, float]]:
    """Project world points to a list of pixel tuples for Pillow.

    :param camera: the camera.
    :param pts: world points ``[K x 3]``.
    :return: ``K`` pixel positions.
    """
    pix, _ = camera.project(pts)
    return [(float(u), float(v)) for u, v in pix]


def _nice_step(span: float) -> float:
    """A round grid spacing (1, 2 or 5 times a power of ten) giving about four cells over ``span``.

    :param span: length to divide (m).
    :return: the spacing (m).
    """
    raw = span / 4.0
    power = 10.0 ** np.floor(np.log10(raw))
    for factor in (1.0, 2.0, 5.0, 10.0):
        if factor * power >= raw:
            return float(factor * power)
    return float(10.0 * power)


def _draw_grid(draw: ImageDraw.ImageDraw, camera: Camera, extent: float, unit: float) -> None:
    """Draw a light square grid on the D = 0 plane.

    :param draw: drawing context.
    :param camera: the camera.
    :param extent: half-size of the grid (m).
    :param unit: pixel scale of the layout.
    """
    step = _nice_step(extent)
    n = int(np.floor(extent / step))
    width = max(1, round(unit))
    for k in range(-n, n + 1):
        c = k * step
        for seg in (((c, -extent, 0.0), (c, extent, 0.0)), ((-extent, c, 0.0), (extent, c, 0.0))):
            draw.line(_points(camera, np.array(seg)), fill=_GRID, width=width)


def _draw_world_axes(draw: ImageDraw.ImageDraw, camera: Camera, extent: float, lay: _Layout) -> None:
    """Draw the three world axes through the origin, labelled N, E, D at their positive ends.

    The positive half of each axis is drawn thicker than the negative half.

    :param draw: drawing context.
    :param camera: the camera.
    :param extent: half-length of the axes (m).
    :param lay: the layout (line widths and fonts).
    """
    font = _font(lay.font_size)
    for axis, label in enumerate("NED"):
        tip = np.zeros(3)
        tip[axis] = extent
        origin, pos_end, neg_end = _points(camera, np.stack([np.zeros(3), tip, -tip]))
        draw.line([neg_end, origin], fill=(90, 90, 90), width=max(1, round(1.2 * lay.unit)))
        draw.line([origin, pos_end], fill=_INK, width=max(1, round(2.5 * lay.unit)))
        label_at = _points(camera, (1.09 * tip)[None])[0]
        _text(draw, label_at, label, font)


def _dashed_line(
    draw: ImageDraw.ImageDraw,
    start: tuple[float, float],
    end: tuple[float, float],
    dash: float,
    fill: tuple[int, ...],
    width: int,
) -> None:
    """Draw a dashed line in screen space.

    :param draw: drawing context.
    :param start: first end point (pixels).
    :param end: second end point (pixels).
    :param dash: dash length (pixels); gaps have the same length.
    :param fill: colour.
    :param width: line width (pixels).
    """
    a, b = np.asarray(start), np.asarray(end)
    length = float(np.linalg.norm(b - a))
    n = max(1, int(length / dash))
    for k in range(0, n, 2):
        p = a + (b - a) * (k / n)
        q = a + (b - a) * (min(k + 1, n) / n)
        draw.line([tuple(p), tuple(q)], fill=fill, width=width)


def _draw_ground_marker(
    draw: ImageDraw.ImageDraw, camera: Camera, world_pos: np.ndarray, size: float, unit: float
) -> None:
    """Draw a dashed line from the helicopter down (or up) to the D = 0 plane, and a ring where it lands.

    :param draw: drawing context.
    :param camera: the camera.
    :param world_pos: helicopter position, NED ``[3]`` (m).
    :param size: model size (m).
    :param unit: pixel scale of the layout.
    """
    foot = np.array([world_pos[0], world_pos[1], 0.0])
    angles = np.linspace(0.0, 2.0 * np.pi, 24, endpoint=False)
    ring = foot + 0.35 * size * np.stack([np.cos(angles), np.sin(angles), np.zeros_like(angles)], axis=1)
    draw.polygon(_points(camera, ring), fill=(120, 120, 120, 50), outline=(150, 150, 150))
    start, end = _points(camera, np.stack([world_pos, foot]))
    _dashed_line(draw, start, end, dash=5.0 * unit, fill=(120, 120, 120), width=max(1, round(unit)))


def _shade(base: np.ndarray, normal: np.ndarray, light: np.ndarray) -> tuple[int, int, int]:
    """Flat Lambert shading of a face.

    :param base: base colour ``[3]`` (0..255).
    :param normal: unit outward normal ``[3]``.
    :param light: unit direction towards the light ``[3]``.
    :return: the shaded RGB colour.
    """
    factor = 0.45 + 0.55 * max(0.0, float(normal @ light))
    r, g, b = np.clip(base * factor, 0, 255).astype(int)
    return int(r), int(g), int(b)


def _helicopter_primitives(
    camera: Camera,
    model: HelicopterModel,
    rotation: np.ndarray,
    world_pos: np.ndarray,
    size: float,
) -> list[tuple[float, str, Any]]:
    """The helicopter's polygons and lines with their depths, for painter's-algorithm drawing.

    :param camera: the camera.
    :param model: the helicopter model (body frame, unit size).
    :param rotation: body→world rotation ``[3 x 3]``.
    :param world_pos: helicopter position, NED ``[3]`` (m).
    :param size: model size (m).
    :return: ``(depth, kind, data)`` tuples; ``kind`` is ``"polygon"`` with ``(points, fill, outline)`` or
        ``"line"`` with ``(points, fill, width)``.
    """
    eye, right, _, forward = camera.basis()

    def to_world(body_pts: np.ndarray) -> np.ndarray:
        return world_pos + size * body_pts.reshape(-1, 3) @ rotation.T

    # Light from above, a little towards the viewer and from the left, so that adjacent faces differ.
    light = 0.5 * (-forward) - 0.4 * right + np.array([0.0, 0.0, -0.8])
    light /= np.linalg.norm(light)
    prims: list[tuple[float, str, Any]] = []
    corners = to_world(model.fuselage)
    solid_centre = corners.mean(axis=0)
    for index, face in enumerate(model.faces):
        pts = corners[list(face)]
        centre = pts.mean(axis=0)
        # The plane's normal, turned to point out of the (convex) solid.
        normal = np.cross(pts[1] - pts[0], pts[2] - pts[0])
        normal /= np.linalg.norm(normal)
        if normal @ (centre - solid_centre) < 0.0:
            normal = -normal
        if normal @ (eye - centre) <= 0.0:  # back face of a convex solid: hidden
            continue
        base = _NOSE_COLOUR if index == model.nose_face else _BODY_COLOUR
        depth = float(camera.project(centre)[1])
        prims.append((depth, "polygon", (_points(camera, pts), _shade(base, normal, light), (20, 30, 50))))
    rotor = to_world(model.rotor)
    prims.append(
        (
            float(camera.project(rotor.mean(axis=0))[1]),
            "polygon",
            (_points(camera, rotor), (90, 95, 110, 70), (50, 55, 70)),
        )
    )
    fin = to_world(model.fin)
    prims.append(
        (
            float(camera.project(fin.mean(axis=0))[1]),
            "polygon",
            (_points(camera, fin), tuple(int(c) for c in 0.8 * _BODY_COLOUR), (20, 30, 50)),
        )
    )
    segments = to_world(model.segments).reshape(-1, 2, 3)
    for seg, rel_width in zip(segments, model.segment_widths, strict=True):
        depth = float(camera.project(seg.mean(axis=0))[1])
        width = max(1, round(rel_width * camera.focal * size / depth))
        prims.append((depth, "line", (_points(camera, seg), (35, 40, 55), width)))
    return prims


def _draw_arrow(
    draw: ImageDraw.ImageDraw,
    start: tuple[float, float],
    end: tuple[float, float],
    fill: tuple[int, ...],
    width: int,
    head: float,
) -> None:
    """Draw an arrow in screen space; nothing if it is shorter than a pixel.

    :param draw: drawing context.
    :param start: tail (pixels).
    :param end: tip (pixels).
    :param fill: colour.
    :param width: shaft width (pixels).
    :param head: arrow-head length (pixels), shortened for short arrows.
    """
    a, b = np.asarray(start), np.asarray(end)
    length = float(np.linalg.norm(b - a))
    if length < 1.0:
        return
    direction = (b - a) / length
    normal = np.array([-direction[1], direction[0]])
    head = min(head, 0.6 * length)
    base = b - head * direction
    draw.line([tuple(a), tuple(base)], fill=fill, width=width)
    wing = 0.45 * head
    draw.polygon([tuple(b), tuple(base + wing * normal), tuple(base - wing * normal)], fill=fill)


def _draw_helicopter(
    draw: ImageDraw.ImageDraw,
    lay: _Layout,
    camera: Camera,
    extent: float,
    world_pos: np.ndarray,
    world_vel: np.ndarray,
    rotation: np.ndarray,
) -> None:
    """Draw the moving part of the scene: ground marker, helicopter, body axes and velocity arrow.

    :param draw: drawing context.
    :param lay: the layout.
    :param camera: the camera.
    :param extent: half-extent of the scene (m).
    :param world_pos: position, NED ``[3]`` (m).
    :param world_vel: velocity, NED ``[3]`` (m/s).
    :param rotation: body→world rotation ``[3 x 3]``.
    """
    size = MODEL_SIZE * extent
    _draw_ground_marker(draw, camera, world_pos, size, lay.unit)
    prims = _helicopter_primitives(camera, _model(), rotation, world_pos, size)
    for _, kind, data in sorted(prims, key=lambda item: -item[0]):
        if kind == "polygon":
            draw.polygon(data[0], fill=data[1], outline=data[2])
        else:
            draw.line(data[0], fill=data[1], width=data[2])
    font = _font(lay.small_font_size)
    # Rows of rotation.T are the body axes in world coordinates: axis tips, then label positions.
    ends = np.concatenate(
        [world_pos[None], world_pos + 0.95 * size * rotation.T, world_pos + 1.15 * size * rotation.T]
    )
    centre, *axis_points = _points(camera, ends)
    width = max(1, round(2.5 * lay.unit))
    for axis, (colour, label) in enumerate(zip(_BODY_AXIS_COLOURS, "xyz", strict=True)):
        draw.line([centre, axis_points[axis]], fill=colour, width=width)
        _text(draw, axis_points[3 + axis], label, font, fill=colour)
    vel_tip = _points(camera, (world_pos + VELOCITY_ARROW_TIME * world_vel)[None])[0]
    _draw_arrow(draw, centre, vel_tip, _VELOCITY_COLOUR, max(1, round(3 * lay.unit)), 14 * lay.unit)


def _draw_readout(
    draw: ImageDraw.ImageDraw, lay: _Layout, world_pos: np.ndarray, world_vel: np.ndarray
) -> None:
    """Write the position and velocity numbers in the scene's top-left corner.

    :param draw: drawing context.
    :param lay: the layout.
    :param world_pos: position, NED ``[3]`` (m).
    :param world_vel: velocity, NED ``[3]`` (m/s).
    """
    font = _font(lay.small_font_size)
    x, y = lay.scene[0] + 6 * lay.unit, lay.scene[1] + 5 * lay.unit
    col1, col2 = x + 62 * lay.unit, x + 122 * lay.unit
    line_h = 1.3 * lay.small_font_size
    _text(draw, (col1, y), "pos [m]", font, anchor="rt")
    _text(draw, (col2, y), "vel [m/s]", font, anchor="rt")
    for k, name in enumerate("NED"):
        row_y = y + (k + 1) * line_h
        _text(draw, (x, row_y), name, font, anchor="lt")
        _text(draw, (col1, row_y), f"{world_pos[k]:+.2f}", font, anchor="rt")
        _text(draw, (col2, row_y), f"{world_vel[k]:+.2f}", font, anchor="rt")
    _text(
        draw,
        (x, y + 4 * line_h),
        f"speed {np.linalg.norm(world_vel):.2f} m/s (arrow: 1 s)",
        font,
        fill=_VELOCITY_COLOUR,
        anchor="lt",
    )


def _gauge_boxes(lay: _Layout) -> list[tuple[float, float, float, float]]:
    """The four gauge boxes, side by side in the bottom panel.

    :param lay: the layout.
    :return: one ``(left, top, right, bottom)`` box per control.
    """
    left, top, right, bottom = lay.gauges
    width = (right - left) / len(CONTROL_NAMES)
    return [(left + k * width, top, left + (k + 1) * width, bottom) for k in range(len(CONTROL_NAMES))]


def _gauge_dial(box: tuple[float, float, float, float], lay: _Layout) -> tuple[float, float, float]:
    """Centre and radius of a gauge's half disc.

    :param box: gauge box in pixels.
    :param lay: the layout.
    :return: ``(cx, cy, radius)`` in pixels.
    """
    left, top, right, bottom = box
    text_h = 1.25 * lay.font_size
    radius = max(4.0, min(0.40 * (right - left), bottom - top - 2.4 * text_h - 6 * lay.unit))
    return 0.5 * (left + right), top + text_h + 4 * lay.unit + radius, radius


def _draw_gauge_ticks(draw: ImageDraw.ImageDraw, cx: float, cy: float, radius: float, unit: float) -> None:
    """Ticks at -1, -0.5, 0, 0.5, 1; the centre tick is longer and thicker.

    :param draw: drawing context.
    :param cx: dial centre x (pixels).
    :param cy: dial centre y (pixels).
    :param radius: dial radius (pixels).
    :param unit: pixel scale of the layout.
    """
    for tick in (-1.0, -0.5, 0.0, 0.5, 1.0):
        phi = 0.5 * np.pi * (1.0 - tick)
        inner = 0.70 if tick == 0.0 else 0.84
        dx, dy = np.cos(phi), -np.sin(phi)
        start = (cx + inner * radius * dx, cy + inner * radius * dy)
        end = (cx + radius * dx, cy + radius * dy)
        draw.line([start, end], fill=_INK, width=max(1, round((3.0 if tick == 0.0 else 1.2) * unit)))


def _draw_gauge_face(
    draw: ImageDraw.ImageDraw, box: tuple[float, float, float, float], name: str, index: int, lay: _Layout
) -> None:
    """The static part of a control dial: title, half disc, ticks and end labels.

    :param draw: drawing context.
    :param box: gauge box in pixels.
    :param name: control name.
    :param index: action index, shown as ``a<index>``.
    :param lay: the layout.
    """
    cx, cy, radius = _gauge_dial(box, lay)
    font, small = _font(lay.font_size), _font(lay.small_font_size)
    _text(draw, (cx, box[1] + 3 * lay.unit), f"{name} a{index}", font, anchor="mt")
    disc = [cx - radius, cy - radius, cx + radius, cy + radius]
    outline_w = max(1, round(lay.unit))
    draw.pieslice(disc, 180, 360, fill=(255, 255, 255), outline=(120, 120, 120), width=outline_w)
    _draw_gauge_ticks(draw, cx, cy, radius, lay.unit)
    _text(draw, (cx - radius, cy + 2 * lay.unit), "-1", small, fill=(110, 110, 110), anchor="mt")
    _text(draw, (cx + radius, cy + 2 * lay.unit), "+1", small, fill=(110, 110, 110), anchor="mt")


def _draw_gauge_value(
    draw: ImageDraw.ImageDraw, box: tuple[float, float, float, float], value: float, lay: _Layout
) -> None:
    """The moving part of a control dial: a wedge from 0 to the value, the needle and the number.

    :param draw: drawing context.
    :param box: gauge box in pixels.
    :param value: control value; written as given, the needle is clipped to [-1, 1].
    :param lay: the layout.
    """
    cx, cy, radius = _gauge_dial(box, lay)
    clipped = float(np.clip(value, -1.0, 1.0))
    if abs(clipped) > 1e-3:
        # Pillow's angles run clockwise from 3 o'clock, so the top of the dial (value 0) is 270 degrees.
        start, end = sorted((270.0, 270.0 + 90.0 * clipped))
        draw.pieslice([cx - radius, cy - radius, cx + radius, cy + radius], start, end, fill=(125, 175, 235))
        _draw_gauge_ticks(draw, cx, cy, radius, lay.unit)
    phi = 0.5 * np.pi * (1.0 - clipped)
    needle = (cx + 0.93 * radius * np.cos(phi), cy - 0.93 * radius * np.sin(phi))
    draw.line([(cx, cy), needle], fill=(190, 30, 30), width=max(1, round(2.5 * lay.unit)))
    hub = 3.0 * lay.unit
    draw.ellipse([cx - hub, cy - hub, cx + hub, cy + hub], fill=_INK)
    _text(draw, (cx, cy + 5 * lay.unit), f"{value:+.2f}", _font(lay.font_size), anchor="mt")


def cost_fraction(cost: float) -> float:
    """Height of the cost bar as a fraction of its full height (log scale, :data:`COST_LOG10_RANGE`).

    :param cost: immediate cost (``-reward``, non-negative).
    :return: the fraction in [0, 1]; 0 for costs at or below 1e-3 (and NaN), 1 at or above 1e7.
    """
    if np.isnan(cost) or cost <= 0.0:
        return 0.0
    if np.isposinf(cost):
        return 1.0
    low, high = COST_LOG10_RANGE
    return float(np.clip((np.log10(cost) - low) / (high - low), 0.0, 1.0))


def _cost_colour(fraction: float) -> tuple[int, int, int]:
    """Bar colour from green (small cost) over yellow to red (crash-sized cost).

    :param fraction: bar fraction in [0, 1].
    :return: RGB colour.
    """
    stops = np.array([[60, 170, 75], [235, 200, 40], [215, 45, 35]], dtype=np.float64)
    position = fraction * (len(stops) - 1)
    k = min(int(position), len(stops) - 2)
    r, g, b = stops[k] + (position - k) * (stops[k + 1] - stops[k])
    return int(r), int(g), int(b)


def _cost_bar_box(lay: _Layout) -> tuple[float, float, float, float]:
    """The cost bar's rectangle in pixels.

    :param lay: the layout.
    :return: ``(left, top, right, bottom)``.
    """
    left, top, right, bottom = lay.cost
    return (
        left + 0.16 * (right - left),
        top + 14 * lay.unit + 2.4 * lay.font_size,
        left + 0.42 * (right - left),
        bottom - 10 * lay.unit,
    )


def _draw_cost_scale(draw: ImageDraw.ImageDraw, lay: _Layout) -> None:
    """The static part of the cost column: title, empty bar and the decade ticks.

    :param draw: drawing context.
    :param lay: the layout.
    """
    left, top, right, bottom = lay.cost
    draw.rectangle([left, top, right, bottom], fill=_PANEL)
    draw.line([(left, top), (left, bottom)], fill=(200, 200, 205), width=max(1, round(lay.unit)))
    _text(draw, (0.5 * (left + right), top + 6 * lay.unit), "cost", _font(lay.font_size), anchor="mt")
    bar_left, bar_top, bar_right, bar_bottom = _cost_bar_box(lay)
    draw.rectangle([bar_left, bar_top, bar_right, bar_bottom], fill=(255, 255, 255))
    low, high = COST_LOG10_RANGE
    small = _font(lay.small_font_size)
    for decade in range(int(low), int(high) + 1):
        y = bar_bottom - (decade - low) / (high - low) * (bar_bottom - bar_top)
        labelled = decade % 2 == 0
        tick = (5.0 if labelled else 3.0) * lay.unit
        draw.line([(bar_right, y), (bar_right + tick, y)], fill=(90, 90, 90), width=max(1, round(lay.unit)))
        if labelled:
            label = "1" if decade == 0 else f"1e{decade}"
            _text(draw, (bar_right + 7 * lay.unit, y), label, small, fill=(70, 70, 70), anchor="lm")


def _draw_cost_value(draw: ImageDraw.ImageDraw, lay: _Layout, cost: float) -> None:
    """The moving part of the cost column: the filled bar and the number.

    :param draw: drawing context.
    :param lay: the layout.
    :param cost: immediate cost.
    """
    left, top, right, _ = lay.cost
    _text(
        draw,
        (0.5 * (left + right), top + 8 * lay.unit + 1.2 * lay.font_size),
        f"{cost:#.3g}",
        _font(lay.font_size),
        anchor="mt",
    )
    bar_left, bar_top, bar_right, bar_bottom = _cost_bar_box(lay)
    fraction = cost_fraction(cost)
    if fraction > 0.0:
        level = bar_bottom - fraction * (bar_bottom - bar_top)
        draw.rectangle([bar_left, level, bar_right, bar_bottom], fill=_cost_colour(fraction))
    draw.rectangle(
        [bar_left, bar_top, bar_right, bar_bottom], outline=(110, 110, 110), width=max(1, round(lay.unit))
    )


@functools.lru_cache(maxsize=2)
def _panel_layer(width: int, height: int) -> Any:
    """The background with the gauge faces and the cost scale (cached per size; callers copy it).

    :param width: image width in pixels (supersampled).
    :param height: image height in pixels (supersampled).
    :return: a Pillow RGB image.
    """
    image_mod, draw_mod, _ = _require_pil()
    image = image_mod.new("RGB", (width, height), _BACKGROUND)
    draw = draw_mod.Draw(image, "RGBA")
    lay = _layout(width, height)
    draw.rectangle(list(lay.gauges), fill=_PANEL)
    for k, (name, box) in enumerate(zip(CONTROL_NAMES, _gauge_boxes(lay), strict=True)):
        _draw_gauge_face(draw, box, name, k, lay)
    _draw_cost_scale(draw, lay)
    return image


@functools.lru_cache(maxsize=4)
def _static_layer(width: int, height: int, extent: float) -> Any:
    """Everything that does not move: the panels, plus the grid and world axes of the scene.

    Cached per size and scene extent; callers copy it before drawing on it. The scene's static part is
    drawn on its own image and pasted in, so it never spills into the panels.

    :param width: image width in pixels (supersampled).
    :param height: image height in pixels (supersampled).
    :param extent: half-extent of the scene (m).
    :return: a Pillow RGB image.
    """
    image_mod, draw_mod, _ = _require_pil()
    lay = _layout(width, height)
    left, top, right, bottom = (round(v) for v in lay.scene)
    scene = image_mod.new("RGB", (right - left, bottom - top), _BACKGROUND)
    draw = draw_mod.Draw(scene, "RGBA")
    camera = _scene_camera_for_extent(extent, (0.0, 0.0, lay.scene[2] - left, lay.scene[3] - top))
    _draw_grid(draw, camera, extent, lay.unit)
    _draw_world_axes(draw, camera, extent, lay)
    image = _panel_layer(width, height).copy()
    image.paste(scene, (left, top))
    return image


@functools.lru_cache(maxsize=1)
def _model() -> HelicopterModel:
    """The helicopter model, built once."""
    return build_helicopter_model()


def draw_frame(
    world_pos: np.ndarray,
    world_vel: np.ndarray,
    quat_xyzw: np.ndarray,
    action: np.ndarray,
    cost: float,
    *,
    width: int = 480,
    height: int = 480,
) -> np.ndarray:
    """Draw one frame of the helicopter visualisation (report §3.4, Figure 9).

    Pure and headless: the same arguments give the same pixels, and no window is opened.

    :param world_pos: position ``(N, E, D)`` in the world NED frame ``[3]`` (m).
    :param world_vel: velocity ``(vN, vE, vD)`` in the world NED frame ``[3]`` (m/s).
    :param quat_xyzw: body→world orientation quaternion ``(qx, qy, qz, qw)`` ``[4]`` (normalised for drawing).
    :param action: controls ``(aileron, elevator, rudder, collective)`` ``[4]``, nominally in [-1, 1].
    :param cost: immediate cost, ``-reward`` (non-negative), drawn on a log scale from 1e-3 to 1e7.
    :param width: image width in pixels (at least 64).
    :param height: image height in pixels (at least 64).
    :return: the RGB image ``[height x width x 3]``, dtype uint8.
    :raises ValueError: for wrong argument sizes or an image smaller than 64 x 64.
    :raises gymnasium.error.DependencyNotInstalled: if Pillow is missing
        (``pip install "sb3-pilco[render]"``).
    """
    width, height = int(width), int(height)
    if width < 64 or height < 64:
        raise ValueError(f"width and height must be at least 64 pixels, got {width} x {height}.")
    pos = np.clip(_as_vector(world_pos, 3, "world_pos"), -1e4, 1e4)
    vel = np.clip(_as_vector(world_vel, 3, "world_vel"), -1e4, 1e4)
    rotation = quat_to_matrix(_as_vector(quat_xyzw, 4, "quat_xyzw"))
    act = _as_vector(action, 4, "action")
    _, draw_mod, _ = _require_pil()
    ss = SUPERSAMPLE
    lay = _layout(width * ss, height * ss)
    extent = scene_extent(pos)
    image = _static_layer(width * ss, height * ss, extent).copy()
    draw = draw_mod.Draw(image, "RGBA")
    camera = _scene_camera_for_extent(extent, lay.scene)
    _draw_helicopter(draw, lay, camera, extent, pos, vel, rotation)
    _draw_readout(draw, lay, pos, vel)
    for box, value in zip(_gauge_boxes(lay), act, strict=True):
        _draw_gauge_value(draw, box, float(value), lay)
    _draw_cost_value(draw, lay, float(cost))
    if ss > 1:
        image = image.reduce(ss)
    return np.asarray(image, dtype=np.uint8).copy()
