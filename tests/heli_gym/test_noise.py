"""java.util.Random (spec §9.4) and the simulator's Box–Muller order (§4.3 step 2)."""

from __future__ import annotations

import math

import numpy as np

from heli_gym.noise import JavaRandom, java_next_doubles, java_scramble_seed, java_standard_normals


def _python_lcg(seed: int, count: int) -> list[float]:
    """An independent big-integer transcription of the Java API definition."""
    mask = (1 << 48) - 1
    state = (seed ^ 0x5DEECE66D) & mask

    def next_bits(bits: int) -> int:
        nonlocal state
        state = (state * 0x5DEECE66D + 0xB) & mask
        return state >> (48 - bits)

    return [((next_bits(26) << 27) + next_bits(27)) * 2.0**-53 for _ in range(count)]


def test_known_java_values() -> None:
    rng = JavaRandom(42)
    assert rng.next_double() == 0.7275636800328681
    assert rng.next_double() == 0.6832234717598454


def test_matches_big_integer_transcription() -> None:
    for seed in (0, 1, 42, 123456789, -7, 2**63 - 1, -(2**63)):
        rng = JavaRandom(seed)
        assert [rng.next_double() for _ in range(50)] == _python_lcg(seed & 0xFFFFFFFFFFFFFFFF, 50)


def test_scramble_seed() -> None:
    assert java_scramble_seed(0) == 0x5DEECE66D
    assert java_scramble_seed(-1) == (0xFFFFFFFFFFFF ^ 0x5DEECE66D)
    rng = JavaRandom(5)
    rng.next_double()
    rng.set_seed(5)
    assert rng.state == java_scramble_seed(5)


def test_box_muller_x1_first() -> None:
    uniforms = _python_lcg(42, 12)
    expected = [
        math.sqrt(-2.0 * math.log(uniforms[2 * i])) * math.cos(2.0 * math.pi * uniforms[2 * i + 1])
        for i in range(6)
    ]
    assert JavaRandom(42).standard_normals(6).tolist() == expected


def test_batched_streams_are_independent_lcgs() -> None:
    seeds = [3, 99, 3]
    states = np.array([java_scramble_seed(s) for s in seeds], dtype=np.uint64)
    out = np.empty((3, 4))
    java_next_doubles(states, out)
    for row, seed in enumerate(seeds):
        assert out[row].tolist() == _python_lcg(seed, 4)
    normals = np.empty((3, 6))
    java_standard_normals(states, normals)
    assert normals[0].tolist() == normals[2].tolist() != normals[1].tolist()


def test_normals_statistics() -> None:
    values = JavaRandom(2024).standard_normals(200_000)
    se = 1.0 / math.sqrt(values.size)
    assert abs(values.mean()) < 5 * se
    assert abs(values.var() - 1.0) < 5 * math.sqrt(2.0) * se
