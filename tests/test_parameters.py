import dataclasses
import json
import math

import pytest

from pipeline.errors import FileFormatError, ParameterError
from pipeline.parameters import Parameters, parameter_fields


def test_defaults_mirror_table_7():
    p = Parameters()
    assert (p.min_cc_size, p.canny_nonedge_fraction, p.canny_low_ratio, p.tree_step) == (
        20,
        0.7,
        0.4,
        7,
    )
    assert p.max_direction_change == pytest.approx(math.pi / 9)
    assert (p.max_offset, p.max_diff_curvature, p.w_min, p.w_max) == (20, 0.2, 0.75, 2.0)
    assert p.max_extreme_diff == pytest.approx(math.pi / 18)
    assert p.growth_window == 40
    assert (p.enhancement_gain_a, p.enhancement_gain_b) == (35.0, 12.0)


def test_every_field_documents_symbol_unit_and_source():
    for f in parameter_fields():
        for key in ("symbol", "unit", "source", "description", "stage"):
            assert f.metadata.get(key), f"{f.name} lacks {key}"


def test_bad_value_names_field_and_value():
    with pytest.raises(ParameterError, match=r"min_cc_size.*-3"):
        Parameters(min_cc_size=-3)
    with pytest.raises(ParameterError, match=r"canny_nonedge_fraction.*1\.5"):
        Parameters(canny_nonedge_fraction=1.5)
    with pytest.raises(ParameterError, match=r"matcher.*bogus"):
        Parameters(matcher="bogus")
    with pytest.raises(ParameterError, match=r"window_sizes"):
        Parameters(window_sizes=(3, 4))
    with pytest.raises(ParameterError, match=r"w_min"):
        Parameters(w_min=3.0)


def test_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        Parameters().min_cc_size = 3


def test_round_trip_and_strict_reading(tmp_path):
    p = Parameters(min_cc_size=12, window_sizes=(3, 5), matcher="sgbm")
    path = p.save(tmp_path / "p.json")
    assert Parameters.load(path) == p
    doc = json.loads(path.read_text())
    doc["parameters"]["no_such_thing"] = 1
    path.write_text(json.dumps(doc))
    with pytest.raises(FileFormatError, match="no_such_thing"):
        Parameters.load(path)
    doc["parameters"].pop("no_such_thing")
    doc["parameters"]["max_offset"] = 0
    path.write_text(json.dumps(doc))
    with pytest.raises(FileFormatError, match=r"p\.json.*max_offset"):
        Parameters.load(path)
    path.write_text("{not json")
    with pytest.raises(FileFormatError, match="line 1"):
        Parameters.load(path)
    doc = {"format": "catenary.parameters", "version": 99, "parameters": {}}
    path.write_text(json.dumps(doc))
    with pytest.raises(FileFormatError, match="version 99"):
        Parameters.load(path)
