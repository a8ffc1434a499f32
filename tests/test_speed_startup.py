"""Start-up of a process that detects (issue 15): loading the verification model imports only
what the model needs, and trusts no more than skops's own default would."""

from __future__ import annotations

import json
import subprocess
import sys

_SCORE = """
import json, sys
import numpy as np
{before}
from pipeline.verification import SHIPPED_MODEL, _skops_io, load_model
model = load_model(SHIPPED_MODEL)
rng = np.random.default_rng(3)
scores = {{k: model.score(k, rng.normal(size=(50, len(model.card["features"][k])))).tolist()
          for k in model.classifiers}}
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
