"""The simulated teacher's noise model: determinism and each mechanism on hand-built truth."""

from __future__ import annotations

import numpy as np
import pytest

from coglance.labels import PlatformLabel
from coglance.perception.decode import mask_iou
from coglance.perception.teacher.errors import TeacherError
from coglance.perception.teacher.presets import PRESETS
from coglance.perception.teacher.simulated import (
    Distortion,
    NoiseSettings,
    Origin,
    TruthFrame,
    TruthObject,
    confusion_from_diagonal,
    distort_mask,
    simulate_frame,
)

H, W = 60, 80
G, E, B = PlatformLabel.GROUND, PlatformLabel.EITHER, PlatformLabel.BOTH


def rect(x0: int, y0: int, x1: int, y1: int) -> np.ndarray:
    m = np.zeros((H, W), bool)
    m[y0:y1, x0:x1] = True
    return m


def frame(name: str = "f0", *, negatives: bool = True) -> TruthFrame:
    """A wall (either) touching a container (either), a tree (ground), a thicket (both)."""
    occ = (
        TruthObject(key="s0/wall", mask=rect(2, 2, 22, 12), label=E, kind="wall"),
        TruthObject(key="s0/container", mask=rect(23, 2, 40, 14), label=E, kind="container"),
        TruthObject(key="s0/tree", mask=rect(50, 5, 70, 25), label=G, kind="tree"),
        TruthObject(key="s0/thicket", mask=rect(10, 35, 30, 55), label=B, kind="thicket"),
    )
    neg = (
        TruthObject(key="s0/bush", mask=rect(50, 40, 58, 48), label=None, kind="small-bush"),
        TruthObject(key="s0/rock", mask=rect(65, 45, 72, 52), label=None, kind="rock"),
    )
    return TruthFrame(
        name=name, height_px=H, width_px=W, occlusions=occ, negatives=neg if negatives else ()
    )


def quiet(**changes) -> NoiseSettings:
    """No noise at all, then the changes: one mechanism at a time."""
    return NoiseSettings.exact("test").with_(**changes)


def by_source(out) -> dict[tuple[str, ...], object]:
    return {lab.sources: lab for lab in out.labels}


def same(a, b) -> bool:
    return (
        [lab.label for lab in a.labels] == [lab.label for lab in b.labels]
        and all(np.array_equal(x.mask, y.mask) for x, y in zip(a.labels, b.labels, strict=True))
        and a.events == b.events
    )


# -- determinism -----------------------------------------------------------------------


def test_same_frame_settings_and_seed_give_the_same_labels_in_any_call_order() -> None:
    s = PRESETS["no-review"]
    a1 = simulate_frame(frame("a"), s, seed=3)
    b1 = simulate_frame(frame("b"), s, seed=3)
    b2 = simulate_frame(frame("b"), s, seed=3)
    a2 = simulate_frame(frame("a"), s, seed=3)
    assert same(a1, a2) and same(b1, b2)


def test_another_seed_gives_other_labels() -> None:
    s = PRESETS["no-review"]
    outs = [simulate_frame(frame("a"), s, seed=k) for k in range(6)]
    assert not all(same(outs[0], o) for o in outs[1:])


# -- mechanisms --------------------------------------------------------------------------


def test_no_noise_returns_the_truth_exactly() -> None:
    out = simulate_frame(frame(), quiet(), seed=0)
    got = by_source(out)
    assert len(out.labels) == 4
    for o in frame().occlusions:
        lab = got[(o.key,)]
        assert lab.label is o.label and lab.origin is Origin.TRUTH
        assert np.array_equal(lab.mask, o.mask)


def test_missed_occluders_are_those_of_the_missed_class() -> None:
    out = simulate_frame(frame(), quiet(miss_prob=(1.0, 0.0, 0.0)), seed=0)
    assert {lab.sources[0] for lab in out.labels} == {"s0/wall", "s0/container", "s0/thicket"}
    fates = {ev["objects"][0]: ev["fate"] for ev in out.events}
    assert fates["s0/tree"] == "missed" and fates["s0/wall"] == "kept"


def test_adjacent_masks_merge_into_one_covering_both_and_the_gap() -> None:
    f = frame()
    out = simulate_frame(f, quiet(merge_prob=1.0, merge_gap_px=2), seed=0)
    merged = [lab for lab in out.labels if lab.origin is Origin.MERGED]
    assert len(merged) == 1
    (m,) = merged
    assert set(m.sources) == {"s0/wall", "s0/container"}
    wall, container = f.occlusions[0].mask, f.occlusions[1].mask
    assert (m.mask >= (wall | container)).all()
    assert m.mask[5, 22]  # the one-pixel gap between them is closed
    assert by_source(out)[("s0/tree",)].origin is Origin.TRUTH  # far from the others
    assert len(out.labels) == 3


def test_a_merged_mask_takes_its_largest_members_label() -> None:
    big = TruthObject(key="s0/crown", mask=rect(10, 10, 40, 40), label=G)
    small = TruthObject(key="s0/wall", mask=rect(41, 10, 50, 20), label=B)
    f = TruthFrame(name="m", height_px=H, width_px=W, occlusions=(small, big))
    (lab,) = simulate_frame(f, quiet(merge_prob=1.0), seed=0).labels
    assert lab.label is G and lab.origin is Origin.MERGED


def test_masks_far_apart_are_never_merged() -> None:
    f = frame()
    far = TruthFrame(
        name="x", height_px=H, width_px=W, occlusions=(f.occlusions[2], f.occlusions[3])
    )
    out = simulate_frame(far, quiet(merge_prob=1.0), seed=0)
    assert all(lab.origin is Origin.TRUTH for lab in out.labels) and len(out.labels) == 2


@pytest.mark.parametrize("seed", range(4))
def test_misaligned_masks_are_distorted_and_recorded(seed: int) -> None:
    out = simulate_frame(frame(), quiet(misalign_prob=1.0), seed=seed)
    truth = {o.key: o.mask for o in frame().occlusions}
    assert len(out.events) == 4
    for ev in out.events:
        assert ev["distortion"]["kind"] in {d.value for d in Distortion}
        assert 0.15 <= ev["distortion"]["severity"] <= 0.85
    for lab in out.labels:
        assert lab.distortion is not None
        assert mask_iou(lab.mask[None], truth[lab.sources[0]][None])[0, 0] < 1.0


def test_shift_moves_the_mask_by_severity_times_its_size() -> None:
    m = rect(20, 20, 40, 40)  # 20 x 20: size 20
    out = distort_mask(m, Distortion.SHIFT, 0.5, 0.0)
    assert out.sum() == m.sum()
    assert np.nonzero(out)[1].min() == 30  # 10 px right
    down = distort_mask(m, Distortion.SHIFT, 0.5, np.pi / 2)
    assert np.nonzero(down)[0].min() == 30  # 10 px down


def test_shift_off_the_frame_loses_pixels() -> None:
    out = distort_mask(rect(70, 20, 80, 30), Distortion.SHIFT, 0.5, 0.0)
    assert out.sum() == 50


def test_dilate_grows_and_contains_erode_shrinks_and_is_contained() -> None:
    m = rect(20, 20, 40, 40)
    grown = distort_mask(m, Distortion.DILATE, 0.4, 0.0)  # radius 4
    shrunk = distort_mask(m, Distortion.ERODE, 0.4, 0.0)  # radius 2
    assert (grown >= m).all() and grown.sum() > m.sum()
    assert grown[20 - 4, 30] and not grown[20 - 5, 30]
    assert (shrunk <= m).all() and shrunk.sum() == 16 * 16


def test_crop_keeps_one_side_of_a_line() -> None:
    m = rect(20, 20, 40, 40)
    out = distort_mask(m, Distortion.CROP, 0.25, 0.0)  # cut away the right quarter
    assert (out <= m).all()
    assert np.nonzero(out)[1].max() == 34
    assert out.sum() == 15 * 20


def test_distorting_an_empty_mask_is_empty() -> None:
    for d in Distortion:
        assert not distort_mask(np.zeros((H, W), bool), d, 0.5, 1.0).any()


def test_labels_follow_the_confusion_matrix() -> None:
    cyc = ((0.0, 1.0, 0.0), (0.0, 0.0, 1.0), (1.0, 0.0, 0.0))  # ground→either→both→ground
    out = simulate_frame(frame(), quiet(confusion=cyc), seed=0)
    got = by_source(out)
    assert got[("s0/tree",)].label is E
    assert got[("s0/wall",)].label is B
    assert got[("s0/thicket",)].label is G


def test_confusion_from_diagonal_shares_the_rest_by_the_split() -> None:
    c = confusion_from_diagonal((0.5, 0.9, 0.6))
    assert np.allclose([sum(r) for r in c], 1.0)
    assert c[0] == pytest.approx((0.5, 0.4, 0.1))
    assert c[1] == pytest.approx((0.05, 0.9, 0.05))
    assert c[2] == pytest.approx((0.16, 0.24, 0.6))


def test_flagged_negatives_become_spurious_masks_with_their_own_mask() -> None:
    s = quiet(negative_prob=1.0, spurious_labels=(0.0, 0.0, 1.0))
    out = simulate_frame(frame(), s, seed=0)
    spurious = [lab for lab in out.labels if lab.origin is Origin.NEGATIVE]
    assert {lab.sources[0] for lab in spurious} == {"s0/bush", "s0/rock"}
    negs = {o.key: o.mask for o in frame().negatives}
    for lab in spurious:
        assert lab.label is B and np.array_equal(lab.mask, negs[lab.sources[0]])
    assert not [
        lab
        for lab in simulate_frame(frame(), quiet(), seed=0).labels
        if lab.origin is Origin.NEGATIVE
    ]


def test_background_blobs_avoid_every_object() -> None:
    f = frame()
    taken = np.logical_or.reduce([o.mask for o in (*f.occlusions, *f.negatives)])
    n = 0
    for seed in range(5):
        out = simulate_frame(f, quiet(background_rate=3.0), seed=seed)
        for lab in out.labels:
            if lab.origin is Origin.BACKGROUND:
                n += 1
                assert not (lab.mask & taken).any() and lab.sources == ()
    assert n >= 5


def test_masks_below_the_minimum_are_dropped() -> None:
    tiny = TruthObject(key="s0/post", mask=rect(0, 50, 2, 52), label=E)
    f = TruthFrame(name="t", height_px=H, width_px=W, occlusions=(tiny,))
    assert simulate_frame(f, quiet(min_mask_frac=0.01), seed=0).labels == ()
    assert len(simulate_frame(f, quiet(), seed=0).labels) == 1


def test_jitter_shifts_masks_by_whole_pixels() -> None:
    out = simulate_frame(frame(), quiet(jitter_px=3.0), seed=1)
    truth = {o.key: o.mask for o in frame().occlusions}
    moved = 0
    for lab in out.labels:
        t = truth[lab.sources[0]]
        assert lab.mask.sum() <= t.sum()
        moved += not np.array_equal(lab.mask, t)
    assert moved >= 1


def _missed(settings: NoiseSettings, names: list[str]) -> list[tuple[str, ...]]:
    out = []
    for n in names:
        got = simulate_frame(frame(n), settings, seed=0)
        out.append(tuple(sorted(ev["objects"][0] for ev in got.events if ev["fate"] == "missed")))
    return out


def test_full_persistence_repeats_the_same_mistakes_on_the_same_objects() -> None:
    s = quiet(miss_prob=(0.5, 0.5, 0.5), persistence=1.0)
    assert len(set(_missed(s, [f"f{i}" for i in range(12)]))) == 1


def test_no_persistence_draws_mistakes_afresh_in_every_frame() -> None:
    s = quiet(miss_prob=(0.5, 0.5, 0.5), persistence=0.0)
    assert len(set(_missed(s, [f"f{i}" for i in range(12)]))) > 3


# -- settings and truth checks -----------------------------------------------------------


def test_settings_round_trip_and_reject_bad_values() -> None:
    s = PRESETS["self-review"]
    assert NoiseSettings.from_dict(s.to_dict()) == s
    with pytest.raises(TeacherError, match="miss_prob"):
        s.with_(miss_prob=(0.1, 1.2, 0.0))
    with pytest.raises(TeacherError, match="confusion"):
        s.with_(confusion=((1.0, 0.0, 0.0), (0.5, 0.0, 0.0), (0.0, 0.0, 1.0)))
    with pytest.raises(TeacherError, match="unknown keys"):
        NoiseSettings.from_dict({**s.to_dict(), "typo": 1})
    with pytest.raises(TeacherError, match="background_rate"):
        s.with_(background_rate=-1.0)


def test_truth_frames_check_their_masks_and_labels() -> None:
    with pytest.raises(TeacherError, match="mask"):
        TruthFrame(
            name="x",
            height_px=H,
            width_px=W,
            occlusions=(TruthObject(key="k", mask=np.zeros((3, 3), bool), label=E),),
        )
    with pytest.raises(TeacherError, match="no label"):
        TruthFrame(
            name="x",
            height_px=H,
            width_px=W,
            occlusions=(TruthObject(key="k", mask=rect(0, 0, 5, 5), label=None),),
        )
