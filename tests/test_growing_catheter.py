"""Which valid catheter prediction a growth step takes (3.2.7.1, ``catheter_order``): hand-built
scenes with exact truth.

A straight wire whose continuation Canny misses (a faint stretch: no edge pixels, the gradient
magnitude still shows the wire). With no walls every catheter prediction is valid; taking the
widest (+-3 first) bends each step by the most allowed, and the border predictions, kept to their
side of the catheter path, are dragged off the wire with it. The straightest valid prediction
leaves the borders free to find the wire.
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest
from line_scene import Curve, candidate, render

from pipeline.errors import ParameterError
from pipeline.growing import grow_lines
from pipeline.locations import resource
from pipeline.parameters import Parameters

PARAMS = Parameters()
LITERAL = Parameters.load(resource("presets", "dissertation.json"))
SLOPE = 0.2


def wire_y(x):
    return 60 + SLOPE * x


@pytest.fixture(scope="module")
def faint_continuation():
    """A 3 px wire at disparity 2 across the image, slightly blurred; edge pixels only up to
    x = 170, the candidate over x = 40..160."""
    wire = Curve(y=wire_y, x0=-10, x1=470, width=3, disparity=2.0)
    scene = render([wire])
    scene.rgb = cv2.GaussianBlur(scene.rgb, (0, 0), 1.2)
    gray = cv2.cvtColor(scene.rgb, cv2.COLOR_RGB2GRAY).astype(np.float32)
    scene.magnitude = cv2.magnitude(
        cv2.Sobel(gray, cv2.CV_32F, 1, 0), cv2.Sobel(gray, cv2.CV_32F, 0, 1)
    )
    scene.edge_map = cv2.Canny(gray.astype(np.uint8), 40, 100) > 0
    scene.edge_map[:, 170:] = False
    return scene, candidate(wire, 40, 160, 1)


def grown(scene, line, params):
    result = grow_lines([line], scene.depth, scene.features, scene.preprocessed, params)
    (line,) = result.lines
    offsets = [step.catheter_offset for step in result.records[0].steps]
    deviation = float(np.max(np.abs(line.centre[:, 1] - wire_y(line.centre[:, 0]))))
    return line, offsets, deviation


def test_steps_take_the_straightest_valid_prediction(faint_continuation):
    scene, line = faint_continuation
    line, offsets, deviation = grown(scene, line, PARAMS)
    assert line.centre[:, 0].max() > 460  # grew along the whole faint stretch
    assert offsets and all(k == 0 for k in offsets)
    # measured: 0.5 px (the candidate's own rounding); the widest order 1.1 px
    assert deviation <= 0.75


def test_the_widest_order_bends_every_step_and_drags_the_borders(faint_continuation):
    scene, line = faint_continuation
    line, offsets, deviation = grown(scene, line, LITERAL)
    assert LITERAL.catheter_order == "widest"
    # measured: every step at +-3, the centre up to 1.1 px off the wire
    assert np.mean(np.abs(offsets) == LITERAL.catheter_max_offset) > 0.8
    assert deviation >= 1.0


def test_the_orders_differ_only_in_the_prediction_taken(faint_continuation):
    scene, line = faint_continuation
    widest = dataclasses.replace(PARAMS, catheter_order="widest")
    _, offsets, _ = grown(scene, line, widest)
    assert np.mean(np.abs(offsets) == widest.catheter_max_offset) > 0.8


def test_catheter_order_is_a_choice():
    with pytest.raises(ParameterError, match="catheter_order"):
        Parameters(catheter_order="bent")
