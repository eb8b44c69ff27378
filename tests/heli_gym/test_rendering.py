"""Tests of the helicopter visualisation (``heli_gym.rendering``, report §3.4 / Figure 9)."""

from __future__ import annotations

import importlib
import subprocess
import sys

import gymnasium as gym
import numpy as np
import numpy.typing as npt
import pytest
from gymnasium.error import DependencyNotInstalled

from heli_gym.rendering import frame as frame_module
from heli_gym.rendering.frame import cost_fraction, draw_frame, scene_extent
from heli_gym.rendering.geometry import Camera, quat_to_matrix


def _axis_angle(axis: npt.ArrayLike, angle: float) -> np.ndarray:
    """Quaternion (x, y, z, w) of a rotation about ``axis`` by ``angle``."""
    axis = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    return np.concatenate([np.sin(angle / 2) * axis, [np.cos(angle / 2)]])


def _hamilton(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of (x, y, z, w) quaternions, as spec §4.2 writes it."""
    av, aw, bv, bw = a[:3], a[3], b[:3], b[3]
    return np.concatenate([aw * bv + bw * av + np.cross(av, bv), [aw * bw - av @ bv]])


@pytest.fixture
def state() -> dict[str, np.ndarray | float]:
    rng = np.random.default_rng(0)
    return {
        "world_pos": rng.normal(scale=0.5, size=3),
        "world_vel": rng.normal(scale=0.5, size=3),
        "quat_xyzw": _axis_angle(rng.normal(size=3), 0.3),
        "action": rng.uniform(-1, 1, size=4),
        "cost": 0.7,
    }


def _draw(state: dict, **changes) -> np.ndarray:
    args = {**state, **changes}
    return draw_frame(args["world_pos"], args["world_vel"], args["quat_xyzw"], args["action"], args["cost"])


#: brightest level counted as ink (the axes, labels and needles are drawn in (25, 25, 25)) and darkest level
#: counted as background ((250, 250, 250)); a drawn frame has both, even at 64 x 64 after the supersampling
INK_MAX, BACKGROUND_MIN = 60, 240


def _assert_drawn(image: np.ndarray) -> None:
    """Assert ``image`` shows a drawing: dark ink on a light background, not one flat colour."""
    assert int(image.max(axis=2).min()) <= INK_MAX, "no ink: nothing is drawn"
    assert int(image.min(axis=2).max()) >= BACKGROUND_MIN, "no light background"


# --- geometry ----------------------------------------------------------------------------------------


def test_quat_to_matrix_matches_hamilton_rotation() -> None:
    rng = np.random.default_rng(1)
    for _ in range(20):
        q = _axis_angle(rng.normal(size=3), rng.uniform(-np.pi, np.pi))
        v = rng.normal(size=3)
        conj = np.concatenate([-q[:3], q[3:]])
        expected = _hamilton(_hamilton(q, np.concatenate([v, [0.0]])), conj)[:3]
        np.testing.assert_allclose(quat_to_matrix(q) @ v, expected, atol=1e-12)


def test_quat_to_matrix_normalises_and_handles_zero() -> None:
    q = _axis_angle([0.0, 0.0, 1.0], 0.4)
    np.testing.assert_allclose(quat_to_matrix(1.01 * q), quat_to_matrix(q), atol=1e-12)
    np.testing.assert_array_equal(quat_to_matrix(np.zeros(4)), np.eye(3))
    # A yaw of +90 degrees turns the nose (body x) from north to east (NED).
    np.testing.assert_allclose(
        quat_to_matrix(_axis_angle([0, 0, 1], np.pi / 2)) @ [1, 0, 0], [0, 1, 0], atol=1e-12
    )


def test_camera_shows_down_as_down_the_screen() -> None:
    camera = Camera(np.zeros(3), np.deg2rad(240.0), np.deg2rad(22.0), 8.0, 500.0, (200.0, 200.0))
    pix, depth = camera.project(np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, -1.0]]))
    assert pix[1, 1] > pix[0, 1] > pix[2, 1]  # +D is lower on the screen, -D higher
    np.testing.assert_allclose(pix[0], [200.0, 200.0])
    assert np.all(depth > 0)


# --- draw_frame ----------------------------------------------------------------------------------------


def test_frame_shape_dtype_and_default_size(state: dict) -> None:
    image = _draw(state)
    assert image.shape == (480, 480, 3)
    assert image.dtype == np.uint8
    assert image.flags.writeable
    _assert_drawn(image)


@pytest.mark.parametrize(("width", "height"), [(480, 480), (640, 360), (200, 300), (64, 64)])
def test_width_and_height_are_honoured(state: dict, width: int, height: int) -> None:
    image = draw_frame(
        state["world_pos"],
        state["world_vel"],
        state["quat_xyzw"],
        state["action"],
        state["cost"],
        width=width,
        height=height,
    )
    assert image.shape == (height, width, 3)
    assert image.dtype == np.uint8
    _assert_drawn(image)


def test_frame_is_deterministic(state: dict) -> None:
    np.testing.assert_array_equal(_draw(state), _draw(state))


@pytest.mark.parametrize(
    "change",
    [
        {"world_pos": np.array([0.4, -0.3, 0.2])},
        {"world_pos": np.array([9.0, 4.0, -3.0])},  # far away: the view zooms out
        {"world_vel": np.array([2.0, -1.0, 0.5])},
        {"quat_xyzw": np.array([0.0, 0.0, 0.0, 1.0])},
        {"quat_xyzw": _axis_angle([1.0, 0.0, 0.0], 0.25)},
        {"action": np.array([-1.0, 0.0, 0.5, 1.0])},
        {"cost": 3.0e4},
        {"cost": 0.0},
    ],
)
def test_frame_changes_with_the_state(state: dict, change: dict) -> None:
    assert not np.array_equal(_draw(state), _draw(state, **change))


@pytest.mark.parametrize("index", range(4))
def test_each_control_moves_its_own_gauge(state: dict, index: int) -> None:
    action = np.array(state["action"])
    action[index] = -action[index] if abs(action[index]) > 0.2 else 0.9
    diff = np.any(_draw(state) != _draw(state, action=action), axis=2)
    cols = np.flatnonzero(diff.any(axis=0))
    rows = np.flatnonzero(diff.any(axis=1))
    # Only the bottom panel changes, within the column of this gauge.
    scene_w = 480 - max(0.14 * 480, 40.0)
    assert rows.min() >= 0.7 * 480
    assert index * scene_w / 4 - 1 <= cols.min() and cols.max() <= (index + 1) * scene_w / 4 + 1


def test_cost_scale() -> None:
    assert cost_fraction(0.0) == 0.0
    assert cost_fraction(float("nan")) == 0.0
    assert cost_fraction(1e-3) == 0.0
    assert cost_fraction(1.0) == pytest.approx(0.3)
    assert cost_fraction(1e7) == 1.0
    assert cost_fraction(float("inf")) == 1.0
    assert cost_fraction(1.0491e7) == 1.0  # the largest crash penalty, P * 5999 (spec §6)
    assert cost_fraction(0.1) < cost_fraction(0.2) < cost_fraction(5.0)


def test_scene_extent_grows_in_steps() -> None:
    assert scene_extent(np.zeros(3)) == frame_module.MIN_EXTENT
    assert scene_extent(np.array([20.0, 0.0, 0.0])) >= 25.0
    assert scene_extent(np.array([20.0, 0.0, 0.0])) % frame_module.EXTENT_STEP == 0.0


def test_non_finite_input_still_draws(state: dict) -> None:
    """A NaN entry is drawn as 0 and +inf as 1e6 (``_as_vector``): the frame of those finite values."""
    image = _draw(
        state,
        world_pos=np.array([np.nan, 1.0, 0.0]),
        world_vel=np.array([np.inf, 0.0, 0.0]),
        cost=float("inf"),
    )
    assert image.shape == (480, 480, 3)
    _assert_drawn(image)
    finite = _draw(
        state, world_pos=np.array([0.0, 1.0, 0.0]), world_vel=np.array([1e6, 0.0, 0.0]), cost=float("inf")
    )
    np.testing.assert_array_equal(image, finite)


@pytest.mark.parametrize(
    ("name", "bad"),
    [
        ("world_pos", np.zeros(2)),
        ("world_vel", np.zeros(4)),
        ("quat_xyzw", np.zeros(3)),
        ("action", np.zeros(5)),
    ],
)
def test_wrong_sizes_raise_value_error(state: dict, name: str, bad: np.ndarray) -> None:
    with pytest.raises(ValueError, match=name):
        _draw(state, **{name: bad})


def test_too_small_image_raises(state: dict) -> None:
    with pytest.raises(ValueError, match="at least 64"):
        draw_frame(
            state["world_pos"],
            state["world_vel"],
            state["quat_xyzw"],
            state["action"],
            1.0,
            width=32,
            height=480,
        )


@pytest.mark.timing
def test_frame_is_fast_enough(state: dict) -> None:
    """Wall-clock bound on one frame: run it alone (``pytest -m timing``), not beside other work."""
    import time

    _draw(state)  # warm the caches (fonts, static layer)
    times = []
    for _ in range(10):
        start = time.perf_counter()
        _draw(state)
        times.append(time.perf_counter() - start)
    # The best of ten is robust to other processes sharing the cores.
    assert min(times) < 0.030, f"draw_frame took {1e3 * min(times):.1f} ms per frame at best"


# --- optional dependencies ----------------------------------------------------------------------------


def test_missing_pillow_raises_dependency_not_installed(state: dict, monkeypatch: pytest.MonkeyPatch) -> None:
    for name in ("PIL", "PIL.Image", "PIL.ImageDraw", "PIL.ImageFont"):
        monkeypatch.setitem(sys.modules, name, None)
    with pytest.raises(DependencyNotInstalled, match=r'pip install "sb3-pilco\[render\]"'):
        _draw(state)


def test_missing_pygame_raises_dependency_not_installed(monkeypatch: pytest.MonkeyPatch) -> None:
    from heli_gym.rendering.window import HumanWindow

    monkeypatch.setitem(sys.modules, "pygame", None)
    with pytest.raises(DependencyNotInstalled, match=r'pip install "sb3-pilco\[render\]"'):
        HumanWindow(100, 100)


def test_importing_the_package_loads_neither_pillow_nor_pygame() -> None:
    code = (
        "import sys, heli_gym.rendering, heli_gym.rendering.frame, heli_gym.rendering.window; "
        "print('PIL' in sys.modules, 'pygame' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split()[-2:] == ["False", "False"]


# --- human window -------------------------------------------------------------------------------------


@pytest.fixture
def dummy_video(monkeypatch: pytest.MonkeyPatch) -> None:
    try:
        importlib.import_module("pygame")
    except ImportError:
        pytest.skip('pygame is not installed (install the extra: pip install "sb3-pilco[render]")')
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    monkeypatch.setenv("SDL_AUDIODRIVER", "dummy")


#: colours of the halves of :func:`_halves_frame`
LEFT_COLOUR, RIGHT_COLOUR = (200, 10, 10), (10, 10, 200)
#: levels by which pygame's ``smoothscale`` may round a flat colour (it gives 199 for 200)
SCALE_ATOL = 2


def _halves_frame(height: int, width: int) -> np.ndarray:
    """A frame whose left half is :data:`LEFT_COLOUR` and right half :data:`RIGHT_COLOUR`."""
    frame = np.empty((height, width, 3), dtype=np.uint8)
    frame[:, : width // 2] = LEFT_COLOUR
    frame[:, width // 2 :] = RIGHT_COLOUR
    return frame


def _shown() -> np.ndarray:
    """The pixels on the pygame display now, as an ``H x W x 3`` image (pygame stores them ``W x H``)."""
    import pygame

    return pygame.surfarray.array3d(pygame.display.get_surface()).swapaxes(0, 1)


@pytest.mark.usefixtures("dummy_video")
def test_human_window_shows_frames_and_closes_idempotently(state: dict) -> None:
    import pygame

    from heli_gym.rendering.window import HumanWindow

    window = HumanWindow(320, 240, fps=0)
    try:
        assert window.is_open and pygame.display.get_caption()[0] == "HeliCompetition"
        frame = _draw(state)[:240, :320]  # the window's size: shown pixel for pixel
        window.show(frame)
        np.testing.assert_array_equal(_shown(), frame)
        window.show(_halves_frame(480, 480))  # another size: scaled to the window, so each half stays put
        shown = _shown().astype(int)
        assert shown.shape == (240, 320, 3)
        half = (240, 150, 3)  # each half, less 10 columns on either side of the seam
        np.testing.assert_allclose(shown[:, :150], np.broadcast_to(LEFT_COLOUR, half), atol=SCALE_ATOL)
        np.testing.assert_allclose(shown[:, 170:], np.broadcast_to(RIGHT_COLOUR, half), atol=SCALE_ATOL)
        with pytest.raises(ValueError, match="shape"):
            window.show(np.zeros((240, 320), dtype=np.uint8))
    finally:
        window.close()
    assert not window.is_open and not pygame.display.get_init()
    window.close()
    assert not window.is_open
    window.show(np.zeros((240, 320, 3), dtype=np.uint8))  # closed: ignored, no display reopened
    assert not pygame.display.get_init()


@pytest.mark.usefixtures("dummy_video")
def test_human_window_closes_when_the_user_closes_it() -> None:
    """A window-close event (pygame.QUIT) ends the window, and the display, at the next ``show``."""
    import pygame

    from heli_gym.rendering.window import HumanWindow

    window = HumanWindow(64, 64, fps=0)
    try:
        window.show(_halves_frame(64, 64))
        pygame.event.post(pygame.event.Event(pygame.QUIT))
        window.show(np.zeros((64, 64, 3), dtype=np.uint8))
        assert not window.is_open and not pygame.display.get_init()
    finally:
        window.close()


@pytest.mark.usefixtures("dummy_video")
def test_human_window_rejects_bad_arguments() -> None:
    from heli_gym.rendering.window import HumanWindow

    with pytest.raises(ValueError, match="positive"):
        HumanWindow(0, 100)
    with pytest.raises(ValueError, match="fps"):
        HumanWindow(100, 100, fps=-1)


# --- through the env ----------------------------------------------------------------------------------


def test_env_render_rgb_array_changes_with_the_state() -> None:
    import heli_gym.baselines  # importing heli_gym registers HeliCompetition-v0

    env = gym.make("HeliCompetition-v0", render_mode="rgb_array")
    try:
        obs, _ = env.reset(seed=0)
        first = env.render()
        assert isinstance(first, np.ndarray)
        assert first.dtype == np.uint8 and first.ndim == 3 and first.shape[2] == 3
        for _ in range(5):
            obs, *_ = env.step(heli_gym.baselines.weak_baseline(obs))
        later = env.render()
        assert isinstance(later, np.ndarray)
        assert later.shape == first.shape and later.dtype == np.uint8
        assert not np.array_equal(first, later)
    finally:
        env.close()


@pytest.mark.usefixtures("dummy_video")
def test_env_render_human_opens_a_window() -> None:
    """``reset`` and ``step`` show, in a window, the frame that ``rgb_array`` returns for the same state."""
    import pygame

    import heli_gym  # noqa: F401  (registers HeliCompetition-v0)

    env = gym.make("HeliCompetition-v0", render_mode="human")
    twin = gym.make("HeliCompetition-v0", render_mode="rgb_array")
    try:
        env.reset(seed=0)
        twin.reset(seed=0)
        assert pygame.display.get_caption()[0] == "HeliCompetition"
        first = twin.render()
        assert isinstance(first, np.ndarray)
        np.testing.assert_array_equal(_shown(), first)
        action = np.array([0.3, -0.2, 0.1, 0.5])
        env.step(action)
        twin.step(action)
        later = twin.render()
        assert isinstance(later, np.ndarray) and not np.array_equal(later, first)
        np.testing.assert_array_equal(_shown(), later)
    finally:
        env.close()
        twin.close()
    assert not pygame.display.get_init()
