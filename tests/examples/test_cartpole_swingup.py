"""Tests of the pilco-matlab cart-pole swing-up env (examples/envs/cartpole_swingup.py).

The reference physics here is written independently of the env: the closed-form ODE as it stands in
pilco-matlab's ``scenarios/cartPole/dynamics_cp.m`` (the env solves the equivalent mass-matrix form), a
fine fixed-step RK4 (the env uses scipy's adaptive DOP853), the energy of the same file's two-argument
branch, and the cost of ``loss_cp.m`` in its matrix form ``W = Q / cw^2`` on the trig-augmented state.
"""

import math
import pickle
import sys
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

REPO_ROOT = Path(__file__).resolve().parents[2]
if str(REPO_ROOT) not in sys.path:
    sys.path.insert(0, str(REPO_ROOT))

from examples.envs import CARTPOLE_SWINGUP_ID  # noqa: E402
from examples.envs.cartpole_swingup import (  # noqa: E402
    CartPoleParams,
    CartPoleSwingUpEnv,
    mechanical_energy,
    state_derivative,
    tip_position,
)

# pilco-matlab's numbers, typed again here from scenarios/cartPole/ so that a changed constant in the env
# fails a test: dynamics_cp.m (M, m, l, b, g), settings_cp.m (dt, T, maxU, mu0, S0, cost.width, cost.p).
PILCO = {"M": 0.5, "m": 0.5, "l": 0.5, "b": 0.1, "g": 9.82}
DT, T, MAX_U, WIDTH = 0.1, 4.0, 10.0, 0.25
MU0, S0_STD = np.zeros(4), np.full(4, 0.1)

# Warnings that check_env gives for any env with an unbounded observation space or a non-normalised action
# space; Gymnasium's own MuJoCo tests ignore the same three (tests/envs/mujoco/test_mujoco_v5.py).
CHECK_ENV_IGNORE_WARNINGS = (
    "A Box observation space minimum value is -infinity",
    "A Box observation space maximum value is infinity",
    "For Box action spaces, we recommend using a symmetric and normalized space",
)

# --- independent reference ---------------------------------------------------------------------------------


def pilco_ode(z, f, M=0.5, m=0.5, l=0.5, b=0.1, g=9.82):
    """dz/dt written as in dynamics_cp.m, for z = [x, dx, dtheta, theta] (floats)."""
    _, dx, dth, th = z
    s, c = math.sin(th), math.cos(th)
    ddx = (2 * m * l * dth**2 * s + 3 * m * g * s * c + 4 * f - 4 * b * dx) / (4 * (M + m) - 3 * m * c**2)
    ddth = (-3 * m * l * dth**2 * s * c - 6 * (M + m) * g * s - 6 * (f - b * dx) * c) / (
        4 * l * (m + M) - 3 * m * l * c**2
    )
    return (dx, ddx, ddth, dth)


def reference_step(z, f, n=1000, **params):
    """Zero-order hold over DT by n classical RK4 steps (h = 1e-4 s, about 2e-10 from converged here)."""
    h = DT / n
    z = tuple(float(v) for v in z)
    for _ in range(n):
        k1 = pilco_ode(z, f, **params)
        k2 = pilco_ode(tuple(a + 0.5 * h * k for a, k in zip(z, k1, strict=True)), f, **params)
        k3 = pilco_ode(tuple(a + 0.5 * h * k for a, k in zip(z, k2, strict=True)), f, **params)
        k4 = pilco_ode(tuple(a + h * k for a, k in zip(z, k3, strict=True)), f, **params)
        z = tuple(
            a + h / 6 * (p + 2 * q + 2 * r + s) for a, p, q, r, s in zip(z, k1, k2, k3, k4, strict=True)
        )
    return np.array(z)


def pilco_energy(z, M=0.5, m=0.5, l=0.5, g=9.82, **_):
    """Total mechanical energy as in the two-argument branch of dynamics_cp.m."""
    _, dx, dth, th = z
    return (M + m) * dx**2 / 2 + m * l**2 * dth**2 / 6 + m * l * (dx * dth - g) * math.cos(th) / 2


def pilco_loss(z, ell=0.5, cw=WIDTH):
    """loss_cp.m for a point state: lossSat with W = Q / cw^2 on [x, dx, dtheta, theta, sin, cos]."""
    aug = np.concatenate([z, [math.sin(z[3]), math.cos(z[3])]])
    target = np.array([0.0, 0.0, 0.0, math.pi, math.sin(math.pi), math.cos(math.pi)])
    q = np.zeros((6, 6))
    q[np.ix_([0, 4], [0, 4])] = np.outer([1.0, ell], [1.0, ell])
    q[5, 5] = ell**2
    d = aug - target
    return 1.0 - math.exp(-0.5 * d @ (q / cw**2) @ d)


# Action sequences for the trajectory checks: bang-bang (fast spinning, the hardest case), the uniform
# random forces of pilco-matlab's first rollout (rollout.m without a policy), and a smooth sweep.
ACTION_SEQUENCES = {
    "bang_bang": MAX_U * np.sign(np.sin(0.8 * np.arange(40) + 0.1)),
    "uniform": np.random.default_rng(7).uniform(-MAX_U, MAX_U, 40),
    "smooth": 8.0 * np.sin(0.5 * np.arange(40)),
}

# --- API ---------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("render_mode", [None, "rgb_array"])
def test_check_env_passes(render_mode):
    env = gym.make(CARTPOLE_SWINGUP_ID, render_mode=render_mode)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped, skip_render_check=False)
    unexpected = [
        str(w.message) for w in caught if not any(m in str(w.message) for m in CHECK_ENV_IGNORE_WARNINGS)
    ]
    assert unexpected == []


def test_registered_id_and_published_layout():
    env = gym.make(CARTPOLE_SWINGUP_ID)
    base = env.unwrapped
    assert isinstance(base, CartPoleSwingUpEnv)
    assert env.spec is not None and env.spec.max_episode_steps is None  # the env truncates itself
    assert base.dt == DT
    assert base.metadata["render_fps"] == round(1 / DT)
    assert base.angle_indices == (3,)
    assert base.observation_layout.angle_indices == (3,)
    assert base.observation_layout.names == ("x", "dx", "dtheta", "theta")
    assert base.observation_layout.delta_indices == (0, 1, 2, 3)
    assert base.observation_space.shape == (4,)
    np.testing.assert_array_equal(base.action_space.low, [-MAX_U])
    np.testing.assert_array_equal(base.action_space.high, [MAX_U])


def test_constants_are_pilco_matlabs():
    params = CartPoleSwingUpEnv().params
    assert (params.cart_mass, params.pole_mass, params.pole_length, params.friction, params.gravity) == (
        PILCO["M"],
        PILCO["m"],
        PILCO["l"],
        PILCO["b"],
        PILCO["g"],
    )
    assert CartPoleSwingUpEnv().max_episode_steps == math.ceil(T / DT) == 40


def test_episode_is_truncated_after_the_horizon_and_never_terminates():
    env = CartPoleSwingUpEnv()
    env.reset(seed=0)
    flags = [env.step(np.array([MAX_U * (-1) ** (k // 5)]))[2:4] for k in range(40)]
    assert all(terminated is False for terminated, _ in flags)
    assert [truncated for _, truncated in flags] == [False] * 39 + [True]


# --- dynamics ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "params",
    [
        CartPoleParams(),
        CartPoleParams(cart_mass=1.3, pole_mass=0.2, pole_length=0.8, friction=0.7, gravity=3.0),
    ],
)
def test_state_derivative_is_pilco_matlabs_ode(params):
    rng = np.random.default_rng(1)
    states = rng.uniform([-2, -5, -15, -10], [2, 5, 15, 10], size=(500, 4))
    forces = rng.uniform(-MAX_U, MAX_U, size=500)
    kwargs = {
        "M": params.cart_mass,
        "m": params.pole_mass,
        "l": params.pole_length,
        "b": params.friction,
        "g": params.gravity,
    }
    expected = np.array([pilco_ode(z, f, **kwargs) for z, f in zip(states, forces, strict=True)])
    np.testing.assert_allclose(state_derivative(states, forces, params), expected, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("name", sorted(ACTION_SEQUENCES))
def test_trajectory_matches_an_independent_integration(name):
    """Env steps vs pilco-matlab's ODE under zero-order hold, integrated by fine RK4, over a whole episode."""
    actions = ACTION_SEQUENCES[name]
    env = CartPoleSwingUpEnv()
    z = np.array([0.05, -0.1, 0.1, 0.05])
    env.reset(seed=0, options={"state": z})
    worst, fastest = 0.0, 0.0
    for u in actions:
        env.step(np.array([u]))
        z = reference_step(z, u)
        worst = max(worst, float(np.max(np.abs(env.state - z))))
        fastest = max(fastest, abs(z[2]))
    assert worst < 1e-8, f"largest state difference over the episode: {worst:.3g}"
    assert fastest > 5.0  # the pole really swung (rad/s)


def test_energy_is_conserved_without_friction_and_force():
    params = CartPoleParams(friction=0.0)
    env = CartPoleSwingUpEnv(params=params)
    env.reset(options={"state": [0.0, 0.5, 12.0, 1.0]})  # enough energy to go over the top
    e0 = pilco_energy(env.state)
    assert mechanical_energy(env.state, params) == pytest.approx(e0, rel=1e-14, abs=1e-14)
    for _ in range(40):
        env.step(np.array([0.0]))
        assert pilco_energy(env.state) == pytest.approx(e0, abs=1e-9)
    assert abs(env.state[3]) > 2 * math.pi  # it went over the top, so the test covered all angles


def test_energy_gain_is_the_work_of_the_held_force_without_friction():
    """With b = 0 and a force f held over a step, E(t + dt) - E(t) = f (x(t + dt) - x(t))."""
    env = CartPoleSwingUpEnv(params=CartPoleParams(friction=0.0))
    env.reset(seed=3)
    for u in ACTION_SEQUENCES["uniform"]:
        before = env.state
        env.step(np.array([u]))
        after = env.state
        work = u * (after[0] - before[0])
        assert pilco_energy(after) - pilco_energy(before) == pytest.approx(work, abs=1e-9)


def test_friction_only_removes_energy():
    env = CartPoleSwingUpEnv()
    env.reset(options={"state": [0.0, 2.0, 6.0, 1.0]})
    energies = [pilco_energy(env.state)]
    for _ in range(40):
        env.step(np.array([0.0]))
        energies.append(pilco_energy(env.state))
    steps = np.diff(energies)
    assert np.all(steps < 0)  # the cart moves all the time here, so every step loses energy
    assert energies[0] - energies[-1] > 0.1


# --- start state and observations --------------------------------------------------------------------------


def test_reset_draws_from_mu0_s0():
    n = 20_000
    env = CartPoleSwingUpEnv()
    env.reset(seed=123)
    samples = np.array([env.reset()[0] for _ in range(n)])
    # 5 standard errors: of the mean sigma / sqrt(n), of the std about sigma / sqrt(2n), of a correlation
    # about 1 / sqrt(n).
    np.testing.assert_array_less(np.abs(samples.mean(axis=0) - MU0), 5 * S0_STD / math.sqrt(n))
    np.testing.assert_array_less(np.abs(samples.std(axis=0) - S0_STD), 5 * S0_STD / math.sqrt(2 * n))
    corr = np.corrcoef(samples.T)
    assert np.max(np.abs(corr - np.eye(4))) < 5 / math.sqrt(n)


def test_reset_is_seeded_and_accepts_a_start_state():
    env = CartPoleSwingUpEnv()
    a, _ = env.reset(seed=5)
    b, _ = env.reset(seed=5)
    c, _ = env.reset(seed=6)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    obs, info = env.reset(options={"state": [0.0, 0.0, 0.0, math.pi]})
    np.testing.assert_array_equal(obs, [0.0, 0.0, 0.0, math.pi])
    assert info["loss"] == pytest.approx(0.0, abs=1e-15)


@pytest.mark.parametrize(
    "options",
    [
        {"state": [0.0, 0.0, 0.0]},
        {"state": [0.0, np.nan, 0.0, 0.0]},
        {"state": "up"},
        {"start": [0, 0, 0, 0]},
    ],
    ids=["three_entries", "nan", "string", "unknown_key"],
)
def test_bad_reset_options_raise(options):
    with pytest.raises(ValueError, match="state|option"):
        CartPoleSwingUpEnv().reset(seed=0, options=options)


def test_observation_noise_is_added_to_the_true_state_only():
    n = 20_000
    env = CartPoleSwingUpEnv(observation_noise_std=0.01)
    env.reset(seed=0)
    noise = []
    for _ in range(n):
        obs, _ = env.reset()
        noise.append(obs - env.state)
    noise = np.array(noise)
    np.testing.assert_array_less(np.abs(noise.std(axis=0) - 0.01), 5 * 0.01 / math.sqrt(2 * n))
    np.testing.assert_array_less(np.abs(noise.mean(axis=0)), 5 * 0.01 / math.sqrt(n))
    # The dynamics and the reward use the true state.
    quiet = CartPoleSwingUpEnv()
    start = env.state
    quiet.reset(options={"state": start})
    _, reward, *_ = env.step(np.array([3.0]))
    _, quiet_reward, *_ = quiet.step(np.array([3.0]))
    np.testing.assert_array_equal(env.state, quiet.state)
    assert reward == quiet_reward


# --- reward ------------------------------------------------------------------------------------------------


def test_reward_is_minus_pilco_matlabs_loss_of_the_next_state():
    env = CartPoleSwingUpEnv()
    rng = np.random.default_rng(2)
    for _ in range(50):
        env.reset(options={"state": rng.uniform([-1, -3, -8, -7], [1, 3, 8, 7])})
        obs, reward, _, _, info = env.step(np.array([rng.uniform(-MAX_U, MAX_U)]))
        expected = pilco_loss(env.state)
        assert reward == pytest.approx(-expected, rel=1e-12, abs=1e-14)
        assert info["loss"] == -reward
        assert -1.0 <= reward <= 0.0
        tip = np.array([obs[0] + 0.5 * math.sin(obs[3]), -0.5 * math.cos(obs[3])])
        assert info["tip_distance"] == pytest.approx(np.hypot(tip[0], tip[1] - 0.5), rel=1e-12)
        np.testing.assert_allclose(tip_position(obs), tip, rtol=1e-15)


def test_reward_at_rest_down_and_upright():
    env = CartPoleSwingUpEnv()
    env.reset(options={"state": [0.0, 0.0, 0.0, 0.0]})
    _, down, *_ = env.step(np.array([0.0]))
    assert down == pytest.approx(-(1 - math.exp(-((2 * 0.5) ** 2) / (2 * WIDTH**2))), rel=1e-14)
    env.reset(options={"state": [0.0, 0.0, 0.0, math.pi]})
    _, up, *_ = env.step(np.array([0.0]))
    assert up == pytest.approx(0.0, abs=1e-12)


# --- actions -----------------------------------------------------------------------------------------------


@pytest.mark.timeout(60)  # an adaptive solver fed NaN never finishes
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_actions_raise(bad):
    env = CartPoleSwingUpEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([bad]))


@pytest.mark.timeout(60)
@pytest.mark.parametrize(
    "bad", [np.zeros(2), np.zeros((1, 1)), np.zeros(0), "push", [None]], ids=["2", "1x1", "0", "str", "None"]
)
def test_badly_shaped_or_non_numeric_actions_raise(bad):
    env = CartPoleSwingUpEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(bad)


@pytest.mark.parametrize(("action", "applied"), [(25.0, MAX_U), (-1e9, -MAX_U)])
def test_out_of_range_actions_are_clipped(action, applied):
    clipped, bounded = CartPoleSwingUpEnv(), CartPoleSwingUpEnv()
    clipped.reset(seed=4)
    bounded.reset(seed=4)
    _, _, _, _, info = clipped.step(np.array([action]))
    _, _, _, _, bounded_info = bounded.step(np.array([applied]))
    np.testing.assert_array_equal(clipped.state, bounded.state)
    assert info["force"] == applied and info["action_clipped"] is True
    assert bounded_info["action_clipped"] is False


def test_scalar_action_is_accepted():
    a, b = CartPoleSwingUpEnv(), CartPoleSwingUpEnv()
    a.reset(seed=1)
    b.reset(seed=1)
    a.step(3.0)
    b.step(np.array([3.0]))
    np.testing.assert_array_equal(a.state, b.state)


# --- arguments ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "kwargs",
    [
        {"render_mode": "ansi"},
        {"observation_noise_std": -0.1},
        {"observation_noise_std": float("nan")},
        {"max_episode_steps": 0},
        {"max_episode_steps": True},
        {"max_episode_steps": 2.5},
        {"params": {"gravity": 9.82}},
    ],
    ids=[
        "render_mode",
        "negative_noise",
        "nan_noise",
        "zero_steps",
        "bool_steps",
        "float_steps",
        "params_dict",
    ],
)
def test_bad_arguments_raise(kwargs):
    with pytest.raises(ValueError, match=next(iter(kwargs))):
        CartPoleSwingUpEnv(**kwargs)


@pytest.mark.parametrize(
    "kwargs",
    [{"gravity": float("nan")}, {"pole_mass": 0.0}, {"pole_length": -1.0}, {"friction": -0.1}],
    ids=["nan_gravity", "zero_mass", "negative_length", "negative_friction"],
)
def test_bad_params_raise(kwargs):
    with pytest.raises(ValueError, match=next(iter(kwargs))):
        CartPoleParams(**kwargs)


def test_pickled_env_continues_identically():
    env = CartPoleSwingUpEnv(observation_noise_std=0.01)
    env.reset(seed=9)
    env.step(np.array([2.0]))
    copy = pickle.loads(pickle.dumps(env))
    a = env.step(np.array([-4.0]))
    b = copy.step(np.array([-4.0]))
    np.testing.assert_array_equal(a[0], b[0])
    assert a[1:4] == b[1:4]


# --- rendering ---------------------------------------------------------------------------------------------


def test_render_rgb_array_is_an_image_of_the_state():
    env = CartPoleSwingUpEnv(render_mode="rgb_array")
    env.reset(options={"state": [0.0, 0.0, 0.0, 0.0]})
    down = env.render()
    assert isinstance(down, np.ndarray) and down.dtype == np.uint8 and down.shape == (400, 600, 3)
    env.reset(options={"state": [0.0, 0.0, 0.0, math.pi]})
    up = env.render()
    assert up.shape == (400, 600, 3)
    assert down.min() < 50 and down.max() > 200  # something is drawn on the white background
    hinge_row = 0.45 * 400  # the hinge is drawn 45 % down the frame
    for frame, sign in ((down, 1), (up, -1)):
        rows, _ = np.nonzero((frame[..., 0] > 150) & (frame[..., 1] < 80) & (frame[..., 2] < 80))  # red pole
        assert rows.size > 100
        assert sign * (rows.mean() - hinge_row) > 20  # below the hinge when down, above it when up


def test_render_without_mode_warns_and_returns_none():
    env = CartPoleSwingUpEnv()
    env.reset(seed=0)
    with pytest.warns(UserWarning, match="render_mode"):
        assert env.render() is None


def _shown() -> np.ndarray:
    """The pixels on the pygame display now, as an ``H x W x 3`` image (pygame stores them ``W x H``)."""
    import pygame

    return pygame.surfarray.array3d(pygame.display.get_surface()).swapaxes(0, 1)


def test_render_human_shows_a_window():
    """The window, titled after the env, shows the ``rgb_array`` frame of the same state; close ends it."""
    pygame = pytest.importorskip("pygame")
    env = CartPoleSwingUpEnv(render_mode="human")
    twin = CartPoleSwingUpEnv(render_mode="rgb_array")
    env.reset(seed=0)
    twin.reset(seed=0)
    np.testing.assert_array_equal(_shown(), twin.render())  # reset shows the start state
    assert pygame.display.get_caption()[0] == "CartPoleSwingUp"
    assert env.step(np.array([1.0]))[0].shape == (4,)
    twin.step(np.array([1.0]))
    assert env.render() is None
    np.testing.assert_array_equal(_shown(), twin.render())
    env.close()
    assert not pygame.display.get_init()
    env.close()
