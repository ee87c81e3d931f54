"""Reorganising code must not change results: the tiny main job's data, eval-model table,
Table 1 and box-bumper cells and disentanglement table, bit for bit (``tests/golden.py``)."""

import json
from pathlib import Path

import pytest
from golden import machine, results


def test_the_main_jobs_results_are_unchanged(demo):
    recorded = json.loads((Path(__file__).parent / "golden.json").read_text())
    if recorded.pop("machine") != machine():
        pytest.skip("recorded on another CPU or jax version: floats may round differently here")
    now = results(demo)
    now.pop("machine")
    assert now == recorded
