"""Label-conditional calibration: a guarantee for the claims of one class."""

from __future__ import annotations

import json

import numpy as np
import pytest

from coglance.errors import CalibrationError
from coglance.uq.artifact import load, save
from coglance.uq.synthetic import softmax
from coglance.uq.two_stage import calibrate
from tests.uq.conftest import FIXED_TIME

NAMES = ("person", "distractor")


def people_among_distractors(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """A detector's softmax: few people, many distractors that often look like one,
    and background boxes (label -1) that the detector mostly calls people."""
    rng = np.random.default_rng(seed)
    y = rng.choice([0, 1, -1], size=n, p=[0.2, 0.65, 0.15])
    logits = rng.normal(size=(n, 2))
    ease = rng.gamma(2.0, 0.5, size=n)
    real = y >= 0
    logits[np.flatnonzero(real), y[real]] += 2.5 * ease[real]
    logits[y == 1, 0] += 1.2  # distractors lean towards "person"
    logits[y == -1, 0] += 1.0  # so does background
    return softmax(logits / 0.6), y.astype(np.int64)


def person_claim_error(model, p: np.ndarray, y: np.ndarray) -> float:
    rows = np.flatnonzero(p.argmax(1) == 0)
    batch = model.certify_batch(p[rows])
    cert = rows[batch.certified]
    return float(np.mean(y[cert] != 0))


def test_label_conditional_calibration_bounds_the_error_of_that_class_claims() -> None:
    p, y = people_among_distractors(6000, seed=1)
    test_p, test_y = people_among_distractors(60_000, seed=2)
    marginal = calibrate(p, y, alpha=0.2, delta=0.1, class_names=NAMES, now=FIXED_TIME)
    person = calibrate(
        p, y, alpha=0.2, delta=0.1, class_names=NAMES, top_label="person", now=FIXED_TIME
    )
    # the marginal guarantee holds over all certified labels together, not for persons
    cert = marginal.certify_batch(test_p).certified
    assert np.mean(test_p.argmax(1)[cert] != test_y[cert]) <= 0.2
    assert person_claim_error(marginal, test_p, test_y) > 0.25
    # calibrated on the person claims, certified person claims are wrong at most α
    assert person_claim_error(person, test_p, test_y) <= 0.2
    assert person.top_label == "person"
    assert person.risk.n_calibration == int(np.sum(p.argmax(1) == 0))
    assert person.lambda_hat > marginal.lambda_hat


def test_a_label_conditional_model_refuses_other_predictions_and_round_trips(tmp_path) -> None:
    p, y = people_among_distractors(4000, seed=3)
    person = calibrate(
        p, y, alpha=0.2, delta=0.1, class_names=NAMES, top_label="person", now=FIXED_TIME
    )
    with pytest.raises(CalibrationError, match="most probably 'distractor'"):
        person.certify_one(np.array([0.1, 0.9]))
    path = save(person, tmp_path / "person.json")
    assert json.loads(path.read_text())["data"]["top_label"] == "person"
    back = load(path, class_names=list(NAMES))
    assert back.top_label == "person" and back.lambda_hat == person.lambda_hat
    q = np.array([0.97, 0.03])
    assert type(back.certify_one(q)) is type(person.certify_one(q))
    with pytest.raises(CalibrationError, match="not one of the classes"):
        calibrate(p, y, alpha=0.2, delta=0.1, class_names=NAMES, top_label="bag")
    # a hand-edited artifact naming an unknown class is refused, naming the field
    d = json.loads(path.read_text())
    d["data"]["top_label"] = "bag"
    (tmp_path / "bad.json").write_text(json.dumps(d))
    with pytest.raises(CalibrationError, match=r"data\.top_label"):
        load(tmp_path / "bad.json")
