"""BuildConfig.validate: every field bounded, NaN refused, the flag named."""

from __future__ import annotations

import math
from dataclasses import asdict, fields
from typing import get_args

import pytest

from facedetail.actor import Align, BuildConfig, Correlation, Interpolation, Reference, Tone
from facedetail.alignment import _INTERPOLATION, ALIGN_METHODS, TONE_METHODS
from facedetail.errors import InputError
from facedetail.regions import CORRELATION_MODES

NAN, INF = math.nan, math.inf


def test_the_defaults_are_unchanged_and_valid():
    config = BuildConfig()
    config.validate()
    assert asdict(config) == {
        "grid": 64,
        "levels": 3,
        "reference": "mean",
        "tone": "match",
        "correlation": "stacked",
        "k1": 0.0005,
        "k2": 0.5,
        "max_regions": 24,
        "warp": (2.0, 2.0, 0.5),
        "interpolation": "bicubic",
        "margin": 0.12,
        "texture": "none",
        "align": "piecewise_affine",
    }


def test_the_literal_sets_are_the_ones_the_stages_accept():
    assert set(get_args(Tone)) == set(TONE_METHODS)
    assert set(get_args(Align)) == set(ALIGN_METHODS)
    assert set(get_args(Correlation)) == set(CORRELATION_MODES)
    assert set(get_args(Interpolation)) == set(_INTERPOLATION)
    assert set(get_args(Reference)) == {"mean", "neutral"}


@pytest.mark.parametrize(
    "field,good,bad,pattern",
    [
        (
            "grid",
            [4, 64, 128],
            [3, 129, 200, True, 16.0, NAN, "64"],
            r"--grid must be an integer in 4\.\.128",
        ),
        ("levels", [1, 3, 6], [0, 7, -1, 2.5, NAN], r"--levels must be an integer in 1\.\.6"),
        (
            "max_regions",
            [2, 24, 64],
            [1, 65, 100, 1000, NAN],
            r"--max-regions must be an integer in 2\.\.64",
        ),
        (
            "k1",
            [0, 0.0005, 10],
            [-1e-9, NAN, INF, -INF, None, "0", True],
            r"--k1 must be a finite number >= 0",
        ),
        ("k2", [0.0, 0.5], [-0.5, NAN, INF], r"--k2 must be a finite number >= 0"),
        (
            "reference",
            ["mean", "neutral"],
            ["Mean", "", None, 1],
            r"--reference must be one of mean, neutral",
        ),
        (
            "tone",
            ["match", "equalize", "none"],
            ["x", None],
            r"--tone must be one of match, equalize, none",
        ),
        ("correlation", ["stacked", "x", "y", "mean"], ["z", 0], r"--correlation must be one of"),
        (
            "texture",
            ["none", "flow"],
            ["Flow", "", None, 1],
            r"--texture must be one of none, flow",
        ),
        (
            "align",
            ["piecewise_affine", "beier_neely"],
            ["pwa", "", None],
            r"--align must be one of piecewise_affine, beier_neely",
        ),
        (
            "interpolation",
            ["bicubic", "lanczos", "bilinear"],
            ["nearest"],
            r"interpolation must be one of",
        ),
        (
            "margin",
            [0, 0.12, 1],
            [-0.01, 1.01, NAN, INF],
            r"margin must be a finite number in \[0, 1\]",
        ),
        (
            "warp",
            [(2.0, 2.0, 0.5), [1, 1, 1], (100, 8, 4)],
            [
                (2, 2),
                (2, 2, 0.5, 1),
                (0, 2, 0.5),
                (2, 0, 0.5),
                (2, 2, 0),
                (2, NAN, 0.5),
                (INF, 2, 0.5),
                (101, 2, 0.5),
                (2, 9, 0.5),
                (2, 2, 5),
                "2,2,0.5",
                None,
            ],
            r"warp must be three finite numbers",
        ),
    ],
)
def test_every_field_is_bounded(field, good, bad, pattern):
    for value in good:
        BuildConfig(**{field: value}).validate()
    for value in bad:
        with pytest.raises(InputError, match=pattern):
            BuildConfig(**{field: value}).validate()


def test_every_field_has_a_bound_test():
    tested = {
        "grid",
        "levels",
        "max_regions",
        "k1",
        "k2",
        "reference",
        "tone",
        "correlation",
        "interpolation",
        "margin",
        "warp",
        "texture",
        "align",
    }
    assert {f.name for f in fields(BuildConfig)} == tested


def test_a_refusal_is_one_line_with_the_value_given():
    with pytest.raises(InputError) as info:
        BuildConfig(grid=200).validate()
    message = str(info.value)
    assert "\n" not in message and message.endswith("got 200") and "grid^4" in message
