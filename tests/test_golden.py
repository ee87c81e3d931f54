"""Reorganising code must not change results (``tests/golden.py``): the tiny main job's data,
eval-model table, Table 1 and box-bumper cells and disentanglement table, on every machine
within the spread measured across CPUs, and bit for bit where XLA compiles for the target they
were recorded on."""

import json
from pathlib import Path

import pytest
from golden import differences, results, target

RECORDED = json.loads((Path(__file__).parent / "golden.json").read_text())


def test_the_main_jobs_results_are_unchanged_within_the_spread_across_machines(demo):
    assert differences(results(demo), RECORDED["results"]) == []


def test_the_main_jobs_results_are_unchanged_bit_for_bit_on_the_recording_target(demo):
    here = target()
    if here != RECORDED["target"]:
        pytest.skip(f"recorded for another XLA target ({RECORDED['target']['cpu']}; here {here['cpu']}, "
                    f"jax {here['jax']}): floats may round differently")
    assert results(demo) == RECORDED["results"]
