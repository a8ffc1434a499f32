"""Start-up of a process that detects (issue 15): loading the verification model imports only
what the model needs, and trusts no more than skops's own default would."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

_SCORE = """
import json, sys
import numpy as np
{before}
from pipeline.verification import SHIPPED_MODEL, _skops_io, load_model
model = load_model(SHIPPED_MODEL)
rng = np.random.default_rng(3)
width = {{k: len(v) for k, v in model.card["features"].items()}}
width["mono"] = width["2D"]  # single images' classifier scores the 2D features
scores = {{k: model.score(k, rng.normal(size=(50, width[k]))).tolist() for k in model.classifiers}}
untrusted = _skops_io().get_untrusted_types(data=SHIPPED_MODEL.read_bytes())
others = "sklearn.neural_network" in sys.modules
print(json.dumps({{"scores": scores, "untrusted": untrusted, "others": others}}))
"""


def _run(before: str) -> dict:
    done = subprocess.run(
        [sys.executable, "-c", _SCORE.format(before=before)], capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


def test_the_model_loads_without_importing_all_of_scikit_learn_and_scores_the_same():
    lean = _run("")
    plain = _run("import skops.io  # skops's own import: its trust list of every estimator")
    assert plain["others"] and not lean["others"]  # all_estimators imports every estimator module
    assert lean["scores"] == plain["scores"]
    # without the default list skops reports more types as untrusted, never fewer
    assert set(plain["untrusted"]) < set(lean["untrusted"])


@pytest.fixture(scope="module")
def small_pair():
    from pipeline.synthetic import SceneConfig, generate_pair

    return generate_pair(11, SceneConfig(image_size=(480, 270)))


def _detect(stereo: bool, pair, params):
    from pipeline.run import run_mono, run_pipeline

    if stereo:
        return run_pipeline(pair.left_rgb, pair.right_rgb, pair.calibration, params, rectified=True)
    return run_mono(pair.left_rgb, params)


@pytest.mark.parametrize("stereo", [False, True])
def test_the_model_loads_on_a_thread_before_verification_reads_it(monkeypatch, small_pair, stereo):
    """The first stages run while the model loads; 2D verification starts only once it is in."""
    import pipeline.run as run
    from pipeline.parameters import Parameters
    from pipeline.verification import load_model

    params = Parameters()
    events: list[tuple[str, str, float]] = []

    def slow_load(path):
        events.append(("load", threading.current_thread().name, time.perf_counter()))
        time.sleep(0.5)  # a cold process's imports
        model = load_model(path)
        events.append(("loaded", threading.current_thread().name, time.perf_counter()))
        return model

    verify = run.verify_single_image if not stereo else run.verify_2d

    def timed_verify(*args):
        events.append(("verify", threading.current_thread().name, time.perf_counter()))
        return verify(*args)

    monkeypatch.setattr(run, "load_model", slow_load)
    monkeypatch.setattr(run, "verify_single_image" if not stereo else "verify_2d", timed_verify)
    meanwhile = _detect(stereo, small_pair, params)
    kinds = [e[0] for e in events]
    assert kinds == ["load", "loaded", "verify"]
    assert events[0][1] == "catenary-model-load" != events[2][1]
    assert events[1][2] <= events[2][2]

    monkeypatch.setattr(run, "_load_model_meanwhile", lambda params: None)
    alone = _detect(stereo, small_pair, params)
    assert [c.id for c in meanwhile.stage_lines()["2D verification"]] == [
        c.id for c in alone.stage_lines()["2D verification"]
    ]
    np.testing.assert_array_equal(meanwhile.verification_2d.scores, alone.verification_2d.scores)


def test_a_model_that_cannot_be_read_is_reported_by_verification(tmp_path, small_pair):
    from pipeline.errors import FileFormatError
    from pipeline.parameters import Parameters

    missing = tmp_path / "gone.skops"
    with pytest.raises(FileFormatError, match="gone.skops"):
        _detect(False, small_pair, Parameters(verification_model=str(missing)))
