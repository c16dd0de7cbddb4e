"""Abstaining on the unfamiliar: the novelty score and its out-of-fold threshold on data with a known
answer; the bundle's novelty scorers (round trip, tampering); the verification coroutine taking the
next view for an unfamiliar image and abstaining when every image is; ``viewsel simulate --shift``;
``viewsel evaluate --bundle``; and the verifier node over real DDS going WARN on ``/diagnostics`` for
a camera that keeps sending unfamiliar images. Real bundles (``viewsel train`` on a drawn-rig bag),
the real ONNX backbone, real rclpy nodes."""

from __future__ import annotations

import asyncio
import json
import math
import re
import shutil
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.parameter import Parameter
from scipy.spatial.distance import cdist

from viewsel_ros.bundle import Bundle, load_model, sha256_bytes_of
from viewsel_ros.cli.main import main as cli_main
from viewsel_ros.contract import ViewsConfig
from viewsel_ros.errors import BundleError, ConfigError
from viewsel_ros.io.bags import ContractWriter, TrialReader
from viewsel_ros.nodes.verifier import VerifierNode
from viewsel_ros.runtime.novelty import NoveltyScorer, conformal_threshold
from viewsel_ros.runtime.verify import OK, ERROR, WARN, verify
from viewsel_ros.sim.drawn.rig import DrawnRig, default_views, write_drawn_bag
from viewsel_ros.vision.features import pyramid_pool

sys.path.insert(0, str(Path(__file__).resolve().parent))
from rigs import Executive, FixedRigCamera, RosHarness, Scene, diagnostics_after, values  # noqa: E402

VIEWS = default_views(n_rings=1, per_ring=4, generic=True)  # 5 views
UNFAMILIAR = re.compile(r"(view_\d\d) novelty (\d+\.\d\d) > (\d+\.\d\d)")


# ----------------------------------------------------------------------------- the score, known answers
def maps(rng: np.random.Generator, n: int, C: int = 6, blob: tuple[int, int] = (3, 3), channel: int = 0) -> np.ndarray:
    """(n, C, 7, 7) feature maps: noise, plus a bright blob in ``channel`` at ``blob`` (row, col)."""
    m = rng.gamma(2.0, 0.2, (n, C, 7, 7))
    r, c = blob
    m[:, channel, max(0, r - 1):r + 2, max(0, c - 1):c + 2] += 3.0
    m[:, 1] += rng.uniform(0.5, 1.5, (n, 1, 1))  # a global level that varies between images
    return m


def test_conformal_threshold_is_the_rank_of_the_scores() -> None:
    s = np.random.default_rng(0).permutation(np.arange(1.0, 41.0))     # 1 .. 40
    assert conformal_threshold(s, 0.99) == 40.0                        # rank ceil(0.99 * 41) = 41 > 40: the largest
    assert conformal_threshold(s, 0.9) == 37.0                         # rank ceil(0.9 * 41) = 37
    big = np.arange(1.0, 201.0)
    assert conformal_threshold(big, 0.99) == 199.0                     # rank ceil(0.99 * 201) = 199
    assert conformal_threshold(np.arange(1.0, 10.0), 0.5) == 5.0


def test_oof_scores_are_each_trial_against_the_others_and_set_the_threshold() -> None:
    """Recomputed independently (scipy's distances, the scorer's stored directions): each training
    trial's two distances to its nearest *other* trial, in units of their medians, the larger one;
    the threshold is their conformal rank."""
    rng = np.random.default_rng(1)
    X = pyramid_pool(maps(rng, 30, C=10))
    s = NoveltyScorer(quantile=0.95, n_components=4).fit(X)
    C = 10
    pooled, cells = X[:, :C], X[:, 5 * C:].reshape(30, 9, C)
    g = pooled / np.linalg.norm(pooled, axis=1, keepdims=True)
    lay = ((cells - s.layout_mean_) @ s.layout_components_.T).reshape(30, -1)
    lay /= np.linalg.norm(lay, axis=1, keepdims=True)
    parts = []
    for A in (g, lay):
        D = cdist(A, A)
        np.fill_diagonal(D, np.inf)
        parts.append(D.min(axis=1))
    parts = np.stack(parts, axis=1)
    want = (parts / np.median(parts, axis=0)).max(axis=1)
    np.testing.assert_allclose(s.oof_scores_, want, rtol=1e-5)  # (the features are float32)
    rank = math.ceil(0.95 * 31)
    assert s.threshold_ == pytest.approx(np.sort(want)[rank - 1])
    # the directions are the principal directions of the training regions (orthonormal, ordered)
    np.testing.assert_allclose(s.layout_components_ @ s.layout_components_.T, np.eye(4), atol=1e-9)
    # a training image scores 0: it is its own nearest neighbour
    assert s.score_samples(X[:3]) == pytest.approx(np.zeros(3), abs=1e-6)


def test_unfamiliar_images_are_flagged_familiar_ones_at_most_the_bound() -> None:
    rng = np.random.default_rng(2)
    train = pyramid_pool(maps(rng, 40))
    s = NoveltyScorer(n_components=4).fit(train)
    fresh = pyramid_pool(maps(rng, 400))
    moved = pyramid_pool(maps(rng, 50, blob=(1, 5)))      # the same content elsewhere: a turned camera
    other = pyramid_pool(maps(rng, 50, channel=3))       # other content in the same place: an unseen object
    assert (s.score_samples(moved) > s.threshold_).all()  # layout: the blob is where training never had it
    assert (s.score_samples(other) > s.threshold_).all()
    parts = s.parts(moved)
    assert (parts[:, 1] > parts[:, 0]).all()              # it is the layout part that sees the move
    flagged = (s.score_samples(fresh) > s.threshold_).mean()
    assert flagged < 0.1  # one training set: close to the 1/41 expected, never most of them


def test_false_alarm_rate_over_training_sets_is_the_conformal_bound() -> None:
    """The guarantee itself: over many training sets of n exchangeable images, a fresh image of the
    same kind is flagged with probability <= 1 - ceil(q (n + 1)) / (n + 1) — here 1/(n+1) = 5 % —
    and the rule is not vacuous (it does flag some)."""
    rng = np.random.default_rng(3)
    n, reps = 19, 400
    hits = 0
    for _ in range(reps):
        X = pyramid_pool(maps(rng, n + 1, C=4))
        s = NoveltyScorer(n_components=3).fit(X[:n])
        hits += bool(s.score_samples(X[n])[0] > s.threshold_)
    rate, bound = hits / reps, 1 / (n + 1)
    se = math.sqrt(bound * (1 - bound) / reps)
    assert rate <= bound + 3 * se, (rate, bound)
    assert rate >= 0.005, rate


def test_bad_quantile_and_features_are_refused_in_one_line() -> None:
    from viewsel_ros.errors import DataError

    X = pyramid_pool(maps(np.random.default_rng(4), 10))
    with pytest.raises(ConfigError, match=r"novelty_quantile: must be a number in \[0.5, 1\), got 1.5 \(fix: "):
        NoveltyScorer(quantile=1.5).fit(X)
    with pytest.raises(DataError, match=r"expects pyramid feature vectors shaped \(n, 14 x channels\)"):
        NoveltyScorer().fit(np.zeros((10, 13)))
    with pytest.raises(DataError, match=r"needs at least 2 training trials per view, got 1"):
        NoveltyScorer(n_components=4).fit(X[:1])
    s = NoveltyScorer(n_components=4).fit(X)
    with pytest.raises(DataError, match=r"shaped \(n, 84\), got \(2, 70\)"):
        s.score_samples(np.zeros((2, 70)))


# ----------------------------------------------------------------------------- the turn component
def test_a_turn_moves_the_image_as_the_pinhole_model_says() -> None:
    """K R K^-1, independently: a pan by θ about the camera's vertical axis moves the image centre
    sideways by f tan θ (f from the vertical field of view), a roll about the optical axis leaves it
    in place; and the warped image carries a bright dot where the homography sends it."""
    from viewsel_ros.learn.camera_turn import intrinsics, rotation, turn_homography, turn_image

    w, h, fovy = 320, 240, 50.0
    f = 0.5 * h / math.tan(math.radians(fovy) / 2)
    K = intrinsics(w, h, fovy)
    assert K[0, 0] == pytest.approx(f) and K[1, 1] == pytest.approx(f)
    c = np.array([(w - 1) / 2, (h - 1) / 2, 1.0])
    for axis, angle, shift in [((0, 1, 0), 7.0, (f * math.tan(math.radians(7.0)), 0.0)),
                               ((1, 0, 0), -5.0, (0.0, f * math.tan(math.radians(5.0)))),
                               ((0, 0, 1), 9.0, (0.0, 0.0))]:
        p = turn_homography(w, h, rotation(axis, angle), fovy) @ c
        assert np.abs(np.abs(p[:2] / p[2] - c[:2]) - np.asarray(shift)).max() < 1e-6, (axis, p)
    R = rotation((0.3, 1.0, 0.2), 8.0)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.degrees(math.acos((np.trace(R) - 1) / 2)) == pytest.approx(8.0)
    img = np.zeros((h, w, 3), np.uint8)
    img[118:123, 98:103] = 255                                   # a dot at (100, 120)
    q = turn_homography(w, h, R, fovy) @ np.array([100.0, 120.0, 1.0])
    x, y = q[:2] / q[2]
    out = turn_image(img, R, fovy)
    ys, xs = np.nonzero(out[..., 0] > 128)
    assert abs(xs.mean() - x) < 1.0 and abs(ys.mean() - y) < 1.0
    assert abs(x - 100.0) > 10 and out.shape == img.shape       # it did move (8° is ~30 px here)
    with pytest.raises(ConfigError, match=r"camera turn: axis must be a non-zero 3-vector, got \(0, 0, 0\) \(fix: "):
        rotation((0, 0, 0), 5.0)


def turned_maps(rng: np.random.Generator, base_blobs: list[tuple[int, int]], turns: int, C: int = 6) -> np.ndarray:
    """(n, turns, 14 C): each trial's blob moved by one cell in a random direction (a feature-map turn)."""
    out = []
    for r, c in base_blobs:
        row = []
        for _ in range(turns):
            dr, dc = [(0, 1), (0, -1), (1, 0), (-1, 0), (1, 1), (-1, -1)][int(rng.integers(6))]
            row.append(pyramid_pool(maps(rng, 1, C=C, blob=(r + dr, c + dc)))[0])
        out.append(row)
    return np.asarray(out)


def test_the_turn_component_sees_a_move_and_is_cross_fitted() -> None:
    """Trained with turned copies (the blob one cell away), the turn component flags a moved blob;
    its out-of-fold distance of a trial is computed without that trial: changing the trial's own
    turned copies leaves it, and only it, unchanged — and an in-sample distance would be smaller."""
    from viewsel_ros.errors import DataError

    rng = np.random.default_rng(5)
    n = 30
    train = pyramid_pool(maps(rng, n))
    T = turned_maps(rng, [(3, 3)] * n, 3)
    s = NoveltyScorer(n_components=4, turn_components=4, turn_dims=20).fit(train, X_turned=T)
    assert s.components_ == ("global", "layout", "turn") and s.turn_projection_.shape == (9 * 6, 4)
    moved = pyramid_pool(maps(rng, 40, blob=(2, 3)))
    fresh = pyramid_pool(maps(rng, 200))
    assert (s.score_samples(moved) > s.threshold_).mean() > 0.9
    assert (s.score_samples(fresh) > s.threshold_).mean() < 0.1
    i = 7
    T2 = T.copy()
    T2[i] = turned_maps(np.random.default_rng(6), [(3, 3)], 3)[0] * 1.5
    s2 = NoveltyScorer(n_components=4, turn_components=4, turn_dims=20).fit(train, X_turned=T2)
    assert s2.oof_parts_[i, 2] == pytest.approx(s.oof_parts_[i, 2], rel=1e-9)   # its fold never saw trial i
    changed = ~np.isclose(s2.oof_parts_[:, 2], s.oof_parts_[:, 2], rtol=1e-9)
    assert changed.sum() >= n // 2 and not changed[i]             # the other folds' directions did change
    in_sample = s.parts(train)[:, 2] * s.unit_[2]
    assert np.median(in_sample) < np.median(s.oof_parts_[:, 2])   # why the out-of-fold scores are cross-fitted
    # tampering: the round trip keeps the scores; a bad turned array is refused in one line
    again = NoveltyScorer.from_arrays(s.to_arrays())
    np.testing.assert_allclose(again.score_samples(moved), s.score_samples(moved), rtol=1e-5)
    with pytest.raises(DataError, match=r"novelty fit: turned features must be shaped \(30, turns, 84\) for 30 "
                                        r"trials, got \(29, 3, 84\) \(fix: "):
        NoveltyScorer(n_components=4).fit(train, X_turned=T[:29])
    with pytest.raises(DataError, match=r"novelty: the turn component needs at least 10 training trials, "
                                        r"got 9 \(fix: "):
        NoveltyScorer(n_components=4).fit(train[:9], X_turned=T[:9])


def test_false_alarm_bound_holds_with_the_turn_component() -> None:
    """The guarantee with the cross-fitted turn component: over many training sets of n exchangeable
    images a fresh one is flagged with probability <= 1/(n + 1)."""
    rng = np.random.default_rng(7)
    n, reps = 19, 300
    hits = 0
    for _ in range(reps):
        X = pyramid_pool(maps(rng, n + 1, C=4))
        T = turned_maps(rng, [(3, 3)] * n, 2, C=4)
        s = NoveltyScorer(n_components=3, turn_components=3, turn_dims=12).fit(X[:n], X_turned=T)
        hits += bool(s.score_samples(X[n])[0] > s.threshold_)
    rate, bound = hits / reps, 1 / (n + 1)
    assert rate <= bound + 3 * math.sqrt(bound * (1 - bound) / reps), (rate, bound)
    assert rate >= 0.003, rate


# ----------------------------------------------------------------------------- a real bundle
@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    """A drawn-rig bag, its views file, the bundle `viewsel train` writes (with novelty scorers) and
    one without them (--novelty-quantile 0); clean held-out trials every view judges right."""
    base = tmp_path_factory.mktemp("novelty")
    config, _ = write_drawn_bag(base / "bag", trials=24, seed=3, views=VIEWS)
    config.save(base / "views.yaml")
    common = ["--views", str(base / "views.yaml"), "--folds", "3", "--repeats", "1", "--cache", str(base / "cache")]
    assert cli_main(["train", str(base / "bag"), "--out", str(base / "model"), *common]) == 0
    assert cli_main(["train", str(base / "bag"), "--out", str(base / "plain"), "--novelty-quantile", "0",
                     *common]) == 0
    model = load_model(base / "model")
    drawn = DrawnRig(VIEWS, occlusion_rate=0.0, seed=99)
    found: dict[str, dict[str, np.ndarray]] = {}
    for _ in range(80):
        state, images = drawn.trial()
        if state.label in found:
            continue
        if all(model.classify(v, img).outcome == state.label and model.novelty(v, img)[0] < model.novelty(v, img)[1]
               for v, img in images.items()):
            found[state.label] = images
        if len(found) == 2:
            break
    assert len(found) == 2, "no clean, familiar held-out trials in 80 draws"
    return {"base": base, "model": base / "model", "plain": base / "plain", "config": config, "images": found,
            "ranking": list(model.bundle.selection["ranking"])}


def test_train_stores_a_scorer_per_view_and_the_manifest_summarises_it(rig) -> None:
    b = Bundle.load(rig["model"])
    assert sorted(b.novelty) == sorted(rig["config"].names)
    m = yaml.safe_load((rig["model"] / "manifest.yaml").read_text())
    entry = m["novelty"]
    assert entry["features"] == "pyramid" and entry["quantile"] == 0.99
    for v, arrs in b.novelty.items():
        s = NoveltyScorer.from_arrays(arrs)
        assert entry["views"][v]["threshold"] == pytest.approx(s.threshold_, rel=1e-5)
        assert entry["views"][v]["trials"] == 24 and s.oof_scores_.shape == (24,)
        assert s.threshold_ == pytest.approx(np.sort(s.oof_scores_)[-1])  # n = 24 < 99: the largest
        assert s.components_ == ("global", "layout")                       # no turn component by default
    plain = Bundle.load(rig["plain"])  # without novelty: valid, and the model skips the check
    assert not plain.novelty and "novelty" not in yaml.safe_load((rig["plain"] / "manifest.yaml").read_text())
    assert not load_model(plain).has_novelty


def test_bundle_round_trip_keeps_the_scores(rig, tmp_path: Path) -> None:
    b = Bundle.load(rig["model"])
    again = Bundle.load(b.save(tmp_path / "copy"))
    m1, m2 = load_model(b), load_model(again)
    img = rig["images"]["success"]["view_01"]
    assert m1.novelty("view_01", img) == m2.novelty("view_01", img)
    for v in b.novelty:
        for k, a in b.novelty[v].items():
            np.testing.assert_array_equal(a, again.novelty[v][k])


def test_fit_novelty_with_turns_reads_the_bags_again_and_a_tampered_turn_is_refused(rig) -> None:
    """The opt-in turn component on a real bag: the training images are read again and turned (the
    same seed, the same turned features), every view's scorer gets the third component and the
    arrays survive a round trip; a tampered turn array is refused in one line naming it."""
    from viewsel_ros.training import LoadOptions, fit_novelty, load_dataset, novelty_turned_features

    base = rig["base"]
    loaded = load_dataset(LoadOptions(bags=[base / "bag"], views=base / "views.yaml", novelty=True,
                                      cache_dir=base / "cache"))
    arrays, entry = fit_novelty(loaded, turns=2)
    assert entry["components"] == ["global", "layout", "turn"] and entry["turns"]["per_image"] == 2
    T = novelty_turned_features(loaded, 2)
    assert T.shape == (24, 5, 2, 17920)
    np.testing.assert_array_equal(T, novelty_turned_features(loaded, 2))            # seeded: the same turns
    assert not np.allclose(T[:, :, 0], loaded.dataset.X("pyramid"))                  # and they did turn
    s = NoveltyScorer.from_arrays(arrays["view_02"], n_features=17920)
    assert s.components_ == ("global", "layout", "turn") and s.unit_.shape == (3,)
    assert s.threshold_ == pytest.approx(np.sort(s.oof_scores_)[-1])
    X = loaded.dataset.X("pyramid")[:, 2]
    assert s.parts(X).shape == (24, 3)
    for tamper, needle in [
        (lambda a: a.update(turn_projection=a["turn_projection"][:-5]),
         r"novelty/view_02: turn_projection has shape \(11515, 8\), expected \(11520, k\) \(fix: retrain"),
        (lambda a: a.pop("turn_mean"),
         r"novelty/view_02: holds \['turn_projection'\] of the turn arrays \['turn_mean', 'turn_projection'\]: "
         r"both or neither \(fix: retrain"),
        (lambda a: a.update(unit=a["unit"][:2]), r"novelty/view_02: unit has shape \(2,\), expected \(3,\) \(fix: "),
    ]:
        a = dict(arrays["view_02"])
        tamper(a)
        with pytest.raises(BundleError, match=needle) as err:
            NoveltyScorer.from_arrays(a, where="novelty/view_02")
        assert "\n" not in str(err.value)
    with pytest.raises(ConfigError, match=r"--novelty-turns: must be an integer >= 0, got -1 \(fix: "):
        fit_novelty(loaded, turns=-1)

def _tamper(src: Path, dst: Path, arrays=None, manifest=None) -> Path:
    shutil.copytree(src, dst)
    if arrays is not None:
        with np.load(dst / "weights.npz", allow_pickle=False) as z:
            a = {k: z[k] for k in z.files}
        arrays(a)
        np.savez(dst / "weights.npz", **a)
    m = yaml.safe_load((dst / "manifest.yaml").read_text())
    if manifest is not None:
        manifest(m)
    m["weights"]["sha256"] = sha256_bytes_of(dst / "weights.npz")
    (dst / "manifest.yaml").write_text(yaml.safe_dump(m, sort_keys=False))
    return dst


@pytest.mark.parametrize("case, needle", [
    ("layout_ref", r"novelty/view_00: layout_ref has shape \(24, 5\), expected \(24, 72\) \(fix: retrain"),
    ("nan", r"novelty/view_02: pooled_ref contains NaN or infinity \(fix: retrain"),
    ("missing", r"novelty/view_03: lacks the arrays \['threshold'\] \(fix: retrain"),
    ("threshold", r"manifest.yaml: novelty.views.view_01.threshold: is 9.5, the stored scorer's is "),
    ("no_entry", r"manifest.yaml: novelty: is missing but weights.npz holds novelty arrays for \['view_00'"),
    ("one_view", r"manifest.yaml: novelty.views: lists .* both must be every view of the model"),
])
def test_a_tampered_novelty_scorer_is_refused_in_one_line(rig, tmp_path: Path, case: str, needle: str) -> None:
    def arrays(a):
        if case == "layout_ref":
            a["novelty/view_00/layout_ref"] = a["novelty/view_00/layout_ref"][:, :5]
        elif case == "nan":
            a["novelty/view_02/pooled_ref"][0, 0] = np.nan
        elif case == "missing":
            del a["novelty/view_03/threshold"]
        elif case == "one_view":
            for k in [k for k in a if k.startswith("novelty/view_04/")]:
                del a[k]

    def manifest(m):
        if case == "threshold":
            m["novelty"]["views"]["view_01"]["threshold"] = 9.5
        elif case == "no_entry":
            del m["novelty"]
        elif case == "one_view":
            del m["novelty"]["views"]["view_04"]

    bad = _tamper(rig["model"], tmp_path / case, arrays, manifest)
    with pytest.raises(BundleError, match=needle) as err:
        Bundle.load(bad)
    assert "\n" not in str(err.value)


# ----------------------------------------------------------------------------- the verification coroutine
def run(model, images: dict[str, np.ndarray], **kw):
    calls: list[str] = []

    async def acquire(view: str) -> np.ndarray:
        calls.append(view)
        return images[view]

    return asyncio.run(verify(model, acquire, **kw)), calls


def test_an_unfamiliar_image_is_not_trusted_the_next_view_is(rig) -> None:
    model = load_model(rig["model"])
    top, second = rig["ranking"][:2]
    images = dict(rig["images"]["success"])
    images[top] = np.zeros_like(images[top])  # a covered lens
    v, calls = run(model, images, mode="static", max_views=1)
    assert calls[:2] == [top, second] and v.views_used == [second]
    assert v.level == OK and v.outcome == "success"
    vals = v.values()
    s_top, thr_top = model.novelty(top, images[top])
    assert float(vals[f"novelty_{top}"]) == pytest.approx(s_top, abs=1e-3) and s_top > thr_top
    assert float(vals[f"novelty_{second}"]) < model.novelty_threshold(second)
    assert vals["unfamiliar"] == top
    assert any(f.startswith(f"{top}: unfamiliar image: novelty {s_top:.2f} > threshold {thr_top:.2f}")
               for f in v.faults)
    # the check off: the black frame is classified as before
    off, calls = run(model, images, mode="static", max_views=1, check_novelty=False)
    assert calls == [top] and off.views_used == [top] and not any(k.startswith("novelty_") for k in off.values())
    # familiar images: the same verdict as without the check, with their scores
    clean = rig["images"]["failure"]
    cnn0 = model.extractor.forward_images_
    on, taken = run(model, clean, mode="static")
    assert model.extractor.forward_images_ - cnn0 == len(taken)  # scored and classified: one CNN pass per image
    plain, _ = run(model, clean, mode="static", check_novelty=False)
    assert (on.level, on.outcome, on.views_used, on.probabilities) == (plain.level, plain.outcome, plain.views_used,
                                                                       plain.probabilities)
    assert on.level == ERROR and f"novelty_{on.views_used[0]}" in on.values() and "unfamiliar" not in on.values()


def test_every_image_unfamiliar_abstains_with_the_reason(rig) -> None:
    from viewsel_ros.runtime.verify import parse_verify_message

    model = load_model(rig["model"])
    black = {v: np.zeros_like(img) for v, img in rig["images"]["success"].items()}
    v, calls = run(model, black, mode="static", max_views=2)
    assert sorted(calls) == sorted(model.views)  # every view was tried once
    assert v.level == WARN and v.decided_by == "novelty" and v.views_used == []
    assert v.reason.startswith("unfamiliar: ")
    named = UNFAMILIAR.findall(v.reason)
    assert [n[0] for n in named] == rig["ranking"]  # in the order they were tried
    for view, score, thr in named:
        assert float(score) > float(thr) and float(thr) == pytest.approx(model.novelty_threshold(view), abs=0.006)
    assert v.message.startswith("abstain: iov=- ocv=- confidence=0.000 (unfamiliar: ")
    assert parse_verify_message(v.message)["reason"] == v.reason
    assert v.values()["unfamiliar"].split(",") == rig["ranking"]


def test_an_unfamiliar_iov_image_ranks_statically_and_says_so(rig) -> None:
    model = load_model(rig["model"])
    if model.iov is None:
        pytest.skip("train stored no IOV for this rig")
    images = dict(rig["images"]["success"])
    images[model.iov] = np.zeros_like(images[model.iov])
    v, calls = run(model, images, mode="active")
    assert calls[0] == model.iov and v.mode == "static" and v.iov == ""
    assert v.ranking == rig["ranking"] and model.iov not in v.views_used
    assert f"{model.iov} (IOV) unfamiliar" in v.warning and "ranked by cross-validated accuracy" in v.warning
    assert v.message.endswith(f"warning: {v.warning}")


def test_a_bundle_without_novelty_skips_the_check(rig) -> None:
    model = load_model(rig["plain"])
    images = dict(rig["images"]["success"])
    top = rig["ranking"][0]
    images[top] = np.zeros_like(images[top])
    v, calls = run(model, images, mode="static", max_views=1)
    assert calls == [top] and v.views_used == [top] and "unfamiliar" not in v.values()
    with pytest.raises(BundleError, match=r"novelty: this bundle has no novelty scorers \(fix: retrain"):
        model.novelty(top, images[top])


# ----------------------------------------------------------------------------- viewsel evaluate --bundle
def test_evaluate_reports_the_novelty_of_a_recording_against_a_bundle(rig, tmp_path: Path, capsys) -> None:
    """A recording whose view_02 camera is covered: evaluate --bundle flags every trial of it, and the
    report's scores are what the runtime model computes for those images."""
    drawn = DrawnRig(VIEWS, occlusion_rate=0.0, seed=55)
    bag = tmp_path / "covered"
    with ContractWriter(bag, rig["config"]) as w:
        for i in range(12):
            state, images = drawn.trial("success" if i % 2 else "failure")
            images["view_02"] = np.zeros_like(images["view_02"])
            w.write_trial(f"trial_{i:04d}", images, label=state.label)
    report = tmp_path / "r.json"
    assert cli_main(["evaluate", str(bag), "--views", str(rig["base"] / "views.yaml"), "--report", str(report),
                     "--bundle", str(rig["model"]), "--folds", "3", "--repeats", "1", "--static-only",
                     "--cache", str(tmp_path / "cache")]) == 0
    out = capsys.readouterr().out
    nov = json.loads(report.read_text())["novelty"]
    assert nov["trials"] == 12 and nov["bundle"] == str(rig["model"])
    cov = nov["views"]["view_02"]
    assert cov["fraction_above"] == 1.0 and cov["n_flagged"] == 12
    assert nov["trials_flagged"] == [f"trial_{i:04d}" for i in range(12)]
    assert all(w == "view_02" for w in nov["worst"].values())
    model = load_model(rig["model"])
    trials = list(TrialReader([bag], rig["config"]))
    for v, entry in nov["views"].items():
        want = [model.novelty(v, t.images[v])[0] for t in trials]
        np.testing.assert_allclose(entry["scores"], want, atol=2e-4)
        assert entry["flagged"] == [t.trial_id for t, s in zip(trials, entry["scores"]) if s > entry["threshold"]]
        if v != "view_02":
            assert entry["fraction_above"] < 0.5
    line = next(x for x in out.splitlines() if x.startswith("novelty against "))
    assert "12 of 12 trials have an unfamiliar view" in line and "most unfamiliar view view_02 (100 % of its images)" in line


def test_evaluate_with_a_bundle_without_novelty_says_so(rig, tmp_path: Path, capsys) -> None:
    code = cli_main(["evaluate", str(rig["base"] / "bag"), "--views", str(rig["base"] / "views.yaml"),
                     "--report", str(tmp_path / "r.json"), "--bundle", str(rig["plain"]), "--folds", "3",
                     "--repeats", "1", "--static-only", "--cache", str(rig["base"] / "cache")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and err[-1] == (f"viewsel: error: {rig['plain']}: has no novelty scorers (trained before they "
                                     "existed, or with --novelty-quantile 0) (fix: retrain it with this version of "
                                     "`viewsel train`)")


def test_train_refuses_a_bad_novelty_quantile_before_reading_the_bags(tmp_path: Path, capsys) -> None:
    code = cli_main(["train", str(tmp_path / "no_such_bag"), "--out", str(tmp_path / "m"), "--novelty-quantile", "1.5"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and err[-1] == ("viewsel: error: --novelty-quantile: must be a number in [0.5, 1), got 1.5 (fix: "
                                     "use the default 0.99 (or e.g. 0.995 to flag fewer images); 0 turns the check off "
                                     "in train)")


def test_train_refuses_negative_novelty_turns_before_reading_the_bags(tmp_path: Path, capsys) -> None:
    code = cli_main(["train", str(tmp_path / "no_such_bag"), "--out", str(tmp_path / "m"), "--novelty-turns", "-1"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and err[-1] == ("viewsel: error: --novelty-turns: must be an integer >= 0, got -1 (fix: "
                                     "use 0 (no turn component) or e.g. 4)")


# ----------------------------------------------------------------------------- viewsel simulate --shift
def _simulate(out: Path, *extra: str) -> int:
    return cli_main(["simulate", "--trials", "2", "--seed", "4", "--width", "64", "--height", "48", "--out", str(out),
                     *extra])


def _messages(bag: Path) -> list[tuple[str, int, bytes]]:
    """Every message of the bag's MCAP file: topic, log time, serialized bytes (the file's own
    records, e.g. the writer library's version, are not compared)."""
    from mcap.reader import make_reader

    (path,) = bag.glob("*.mcap")
    with open(path, "rb") as fh:
        return [(c.topic, m.log_time, bytes(m.data)) for _s, c, m in make_reader(fh).iter_messages()]


def _images(bag: Path) -> list[dict[str, np.ndarray]]:
    cfg = ViewsConfig.load(bag.with_name(bag.name + ".views.yaml"))
    return [t.images for t in TrialReader([bag], cfg)]


def test_simulate_shift_is_deterministic_and_the_same_trials_shifted(gl, tmp_path: Path) -> None:
    assert _simulate(tmp_path / "normal") == 0
    assert _simulate(tmp_path / "bump", "--shift", "camera_bump") == 0
    assert _simulate(tmp_path / "bump2", "--shift", "camera_bump") == 0
    assert _messages(tmp_path / "bump") == _messages(tmp_path / "bump2")  # same seed, same message bytes
    truth = {n: yaml.safe_load((tmp_path / f"{n}.truth.yaml").read_text()) for n in ("normal", "bump")}
    assert [s["label"] for s in truth["bump"]["trial_states"]] == [s["label"] for s in truth["normal"]["trial_states"]]
    assert [s["depth_mm"] for s in truth["bump"]["trial_states"]] == [s["depth_mm"] for s in truth["normal"]["trial_states"]]
    bumps = truth["bump"]["shift"]["bump_axis_deg"]
    assert truth["bump"]["shift"]["kind"] == "camera_bump" and len(bumps) == 21
    assert all(5.0 <= b["deg"] <= 10.0 and abs(np.linalg.norm(b["axis"]) - 1) < 1e-3 for b in bumps.values())
    assert "--shift camera_bump" in truth["bump"]["generator"]["command"] and "shift" not in truth["normal"]
    normal, bumped = _images(tmp_path / "normal"), _images(tmp_path / "bump")
    assert all(not np.array_equal(n[v], s[v]) for n, s in zip(normal, bumped) for v in n)


def test_simulate_each_shift_renders_what_it_says(gl, tmp_path: Path) -> None:
    assert _simulate(tmp_path / "normal") == 0
    normal = _images(tmp_path / "normal")
    mean = np.mean([img.mean() for t in normal for img in t.values()])
    got = {}
    for shift in ("dark", "overexposed", "lens_covered", "new_object"):
        assert _simulate(tmp_path / shift, "--shift", shift) == 0
        got[shift] = _images(tmp_path / shift)
    level = {s: np.mean([img.mean() for t in got[s] for img in t.values()]) for s in got}
    assert level["lens_covered"] < 8 and level["dark"] < 0.3 * mean and level["overexposed"] > 1.4 * mean
    assert (np.mean([(img >= 250).mean() for t in got["overexposed"] for img in t.values()])
            > 5 * np.mean([(img >= 250).mean() for t in normal for img in t.values()]) + 0.05)
    truth = yaml.safe_load((tmp_path / "new_object.truth.yaml").read_text())
    frac = [s["shift"]["object_fraction"] for s in truth["trial_states"]]
    assert max(max(f.values()) for f in frac) > 0.02  # it is in view (in front of the detail in a close view)
    cols = [s["shift"]["object"]["colour"] for s in truth["trial_states"]]
    assert all(min(c) == 0.0 for c in cols)  # a pure hue: outside the clutter's colours (every channel >= 0.1)
    changed = [np.abs(n[v].astype(int) - s[v]).max() > 60 for n, s in zip(normal, got["new_object"]) for v in n]
    assert any(changed)


def test_simulate_two_sided_new_object_and_a_bad_shift(gl, tmp_path: Path, capsys) -> None:
    assert _simulate(tmp_path / "car", "--scene", "two_sided", "--shift", "new_object") == 0
    truth = yaml.safe_load((tmp_path / "car.truth.yaml").read_text())
    assert truth["shift"]["kind"] == "new_object" and all("object" in s["shift"] for s in truth["trial_states"])
    assert _simulate(tmp_path / "bad", "--shift", "foggy") == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err == ("viewsel: error: --shift: unknown shift 'foggy' (fix: use one of camera_bump, dark, overexposed, "
                   "lens_covered, new_object)")
    assert not (tmp_path / "bad").exists()


# ----------------------------------------------------------------------------- the node over real DDS
@contextmanager
def world(bundle_dir: Path, images: dict[str, np.ndarray], params: dict | None = None):
    views = Bundle.load(bundle_dir).views
    with RosHarness() as h:
        overrides = {"model_dir": str(bundle_dir), "image_timeout_s": 0.5, "mode": "static", **(params or {})}
        verifier = h.own(VerifierNode(context=h.context,
                                      parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()]))
        scene = Scene(images)
        cam = FixedRigCamera(views, scene, context=h.context)
        ex = Executive(context=h.context)
        h.spin(verifier)
        h.spin(cam, ex)
        ex.wait_connected(cameras=list(cam.pubs.values()))
        yield verifier, scene, ex
        assert not h.errors, "a spin thread died:\n" + "\n".join(h.errors)


def test_diagnostics_warn_for_a_camera_that_keeps_sending_unfamiliar_images(rig) -> None:
    top, second = rig["ranking"][:2]
    images = dict(rig["images"]["success"])
    covered = dict(images)
    covered[top] = np.zeros_like(images[top])
    with world(rig["model"], covered) as (verifier, scene, ex):
        assert verifier.get_parameter("check_novelty").value is True
        for i in range(3):
            ex.trigger(f"c{i}")
            status = ex.wait_verdict(f"c{i}")
            v = values(status)
            assert status.level == DiagnosticStatus.OK and v["views_used"] == second and v["unfamiliar"] == top
            if i == 0:  # one unfamiliar image is not yet a camera that keeps being unfamiliar
                d = diagnostics_after(ex, "c0", 4.0)
                assert "moved or blocked" not in d.message and values(d)["unfamiliar_views"] == ""
        d = diagnostics_after(ex, "c2", 4.0)
        assert d.level == DiagnosticStatus.WARN
        assert d.message.startswith(f"camera {top} moved or blocked? its last 3 images were unfamiliar (novelty ")
        assert values(d)["unfamiliar_views"] == top and values(d)["check_novelty"] == "true"
        # the camera is uncovered: its next image is familiar and the warning goes
        scene.show(images)
        time.sleep(0.2)
        ex.trigger("c3")
        status = ex.wait_verdict("c3")
        assert values(status)["views_used"] == top and "unfamiliar" not in values(status)
        d = diagnostics_after(ex, "c3", 4.0)
        assert d.level == DiagnosticStatus.OK and "moved or blocked" not in d.message
        # check_novelty off (a runtime parameter): the covered camera is classified again
        assert ex.set_parameter("check_novelty", False).successful
        scene.show(covered)
        time.sleep(0.2)
        ex.trigger("c4")
        v = values(ex.wait_verdict("c4"))
        assert v["views_used"] == top and not any(k.startswith("novelty_") for k in v)
