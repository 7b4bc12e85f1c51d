"""The coverage-guided harness's targets (tools/fuzz_atheris.py) on their seeds and on random
inputs, without atheris: they must accept every input the code under test may refuse."""

from __future__ import annotations

import random

from tools.fuzz_atheris import api_seeds, api_target, codec_seeds, codec_target


def test_codec_target_takes_its_seeds_and_random_frames() -> None:
    one_input = codec_target()
    seeds = list(codec_seeds())
    assert len(seeds) == 7  # one frame of each message (BoardControl twice)
    rng = random.Random(1)
    for data in seeds:
        one_input(data)
        for _ in range(200):
            mutated = bytearray(data)
            mutated[rng.randrange(len(mutated))] = rng.randrange(256)
            one_input(bytes(mutated))


def test_api_target_takes_its_seeds_and_random_packets() -> None:
    one_input = api_target()
    rng = random.Random(2)
    for data in api_seeds():
        one_input(data)
        for _ in range(200):
            mutated = bytearray(data)
            mutated[rng.randrange(len(mutated))] = rng.randrange(256)
            one_input(bytes(mutated))
    one_input(b"\xff" * 5000)
