"""Mutation fuzzing of the readers: mutated URDF, TOML and YAML texts either load or raise
`KinchainError` (one line, bounded); no other exception escapes. A fixed seed and a fixed
number of mutated texts per format: every run, on any machine, tries the same texts (a time
budget, as before, tried 4,000-6,000 in 2 s here and fewer on a slower machine, so a failure
found on one machine was not always tried on another)."""

from __future__ import annotations

import random
import warnings
from pathlib import Path

import pytest

import kinchain
import kinchain.urdf as ku
from kinchain import KinchainError
from kinchain._validation import MAX_MESSAGE_CHARS
from kinchain.description import dumps_description, loads_description

DATA = Path(__file__).parent.parent / "urdf" / "data"

#: Mutated texts per format (~0.7 s each on the 2-core development machine).
CASES = 2000
TOKENS = [
    "<", ">", "/>", '"', "'", "=", "[", "]", "{", "}", ",", ":", "&", "*a", "&a ", "- ", "\n",
    "\t", "#", "0", "-1", "1e308", "nan", "inf", "1_0", "9" * 40, "\x00", "\x1b[2J", "é", "]]",
    "[[joints]]", "<joint", "<link", "name", "type", "xyz", "revolute", "prismatic", "!!python/object",
]


def _mutate(rng: random.Random, text: str) -> str:
    for _ in range(rng.randint(1, 4)):
        k = rng.randrange(len(text) + 1)
        op = rng.random()
        if op < 0.3:  # delete a span
            text = text[:k] + text[k + rng.randint(1, 20) :]
        elif op < 0.6:  # insert a token
            text = text[:k] + rng.choice(TOKENS) + text[k:]
        elif op < 0.8:  # duplicate a span
            j = min(len(text), k + rng.randint(1, 200))
            text = text[:j] + text[k:j] + text[j:]
        else:  # change one character
            text = text[:k] + chr(rng.randrange(32, 127)) + text[k + 1 :]
    return text


def _run(seeds: list[str], load, seed: int) -> None:
    rng = random.Random(seed)
    for _ in range(CASES):
        text = _mutate(rng, rng.choice(seeds))
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                load(text)
        except KinchainError as exc:
            msg = str(exc)
            assert "\n" not in msg and len(msg) <= MAX_MESSAGE_CHARS, msg[:200]


def test_fuzz_urdf():
    seeds = [(DATA / "test_robot.urdf").read_text(), (DATA / "edge_cases.urdf").read_text()]

    def load(text: str) -> None:
        robot = ku.parse_urdf(text.encode("utf-8", "surrogatepass"))
        for leaf in robot.leaves[:3]:
            try:
                robot.chain(tip=leaf).fk_all([0.1] * robot.chain(tip=leaf).dof)
            except KinchainError:
                pass

    _run(seeds, load, 1)


@pytest.mark.parametrize("fmt", ["toml", "yaml"])
def test_fuzz_descriptions(fmt):
    if fmt == "yaml":
        pytest.importorskip("yaml")
    from kinchain.loader import load_model

    seeds = [dumps_description(load_model(name), fmt) for name in kinchain.robots.names()]

    def load(text: str) -> None:
        model = loads_description(text, "<fuzz>", fmt=fmt)
        chain = model if isinstance(model, kinchain.Chain) else model.to_chain()
        chain.fk([0.2] * chain.dof)

    _run(seeds, load, 2)
