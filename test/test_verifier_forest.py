"""The verifier node with a forest bundle over real DDS: the ``heatmap`` topic and alignment warnings.

A real forest bundle (test/forestbundle.py: a drawn-rig bag, the real backbone's maps, fitted
forests), the real ONNX backbone, real rclpy peers (test/rigs.py) in a private context; an SVM
bundle trained with ``viewsel train`` on the same bag for the "no heat map" case.
"""

from __future__ import annotations

import sys
import threading
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.parameter import Parameter
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image

from viewsel_ros.vision.alignment import ViewAlignment
from viewsel_ros.bundle import Bundle, load_model
from viewsel_ros.cli.main import main as cli_main
from viewsel_ros.nodes.ros import image_to_rgb, stamp_ns
from viewsel_ros.nodes.verifier import VerifierNode
from viewsel_ros.sim.drawn.rig import DrawnRig, default_views

sys.path.insert(0, str(Path(__file__).resolve().parent))
from forestbundle import make_forest_bundle  # noqa: E402
from rigs import Executive, FixedRigCamera, RosHarness, Scene, diagnostics_after, values, wait_until  # noqa: E402

VIEWS = default_views(n_rings=1, per_ring=3, generic=True)  # the 4 views of make_forest_bundle
VIEWER_QOS = QoSProfile(depth=5, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE)


# ----------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def forest(tmp_path_factory):
    """A forest bundle, the same bundle with an alignment that cannot match the live images on its
    best view, and the scene the cameras show."""
    base = tmp_path_factory.mktemp("verifier_forest")
    fb = make_forest_bundle(base)
    ranking = list(Bundle.load(fb["bundle"]).selection["ranking"])
    _, images = DrawnRig(VIEWS, occlusion_rate=0.0, seed=99).trial()
    H, W = images[ranking[0]].shape[:2]
    # a uniform reference: ECC cannot register anything to it (the live image is kept unaligned)
    aligned = Bundle.load(fb["bundle"])
    aligned.alignments = {ranking[0]: ViewAlignment(reference=np.full((H, W), 128, np.uint8),
                                                    crop=(0, 0, W, H)).to_arrays()}
    aligned_dir = aligned.save(base / "forest_aligned")
    return {**fb, "ranking": ranking, "images": images, "aligned": aligned_dir}


@pytest.fixture(scope="module")
def svm_bundle(forest, tmp_path_factory):
    """An SVM bundle, `viewsel train --static-only` on the forest's bag."""
    out = tmp_path_factory.mktemp("verifier_svm") / "model"
    assert cli_main(["train", str(forest["bag"]), "--views", str(forest["views"]), "--out", str(out),
                     "--folds", "3", "--repeats", "1", "--static-only",
                     "--cache", str(forest["bag"].parent / "cache")]) == 0
    return out


class Viewer:
    """The heat maps a subscriber of ``heatmap`` receives (on the executive's node)."""

    def __init__(self, node: Executive) -> None:
        self._lock = threading.Lock()
        self.images: list[Image] = []
        self.times: list[float] = []
        self.sub = node.create_subscription(Image, "heatmap", self._on, VIEWER_QOS)

    def _on(self, msg: Image) -> None:
        with self._lock:
            self.images.append(msg)
            self.times.append(time.monotonic())

    def count(self) -> int:
        with self._lock:
            return len(self.images)


@contextmanager
def world(bundle_dir: Path, images: dict[str, np.ndarray], params: dict | None = None):
    """The verifier on a fixed rig showing ``images``, an executive and a heat-map viewer, spinning;
    yields (verifier, executive, viewer)."""
    views = Bundle.load(bundle_dir).views
    with RosHarness() as h:
        overrides = {"model_dir": str(bundle_dir), "image_timeout_s": 1.0, **(params or {})}
        verifier = h.own(VerifierNode(context=h.context,
                                      parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()]))
        cam = FixedRigCamera(views, Scene(images), context=h.context)
        ex = Executive(context=h.context)
        viewer = Viewer(ex)
        h.spin(verifier)
        h.spin(cam, ex)
        ex.wait_connected(cameras=list(cam.pubs.values()))
        if verifier._heatmap_pub is not None:
            assert wait_until(lambda: viewer.sub.get_publisher_count() > 0, 5.0), "heatmap not discovered"
        yield verifier, ex, viewer
        assert not h.errors, "a spin thread died:\n" + "\n".join(h.errors)


# ----------------------------------------------------------------------------- heat map
def test_heatmap_of_the_ocv_image_follows_each_verdict(forest):
    images, ranking = forest["images"], forest["ranking"]
    # pair_window_s 0: the verify call below runs a verification of its own (not h1's verdict again)
    with world(forest["bundle"], images, params={"pair_window_s": 0.0}) as (verifier, ex, viewer):
        assert verifier.get_parameter("publish_heatmap").value is True  # the default
        ex.trigger("h1")
        status = ex.wait_verdict("h1")
        v = values(status)
        assert status.level in (DiagnosticStatus.OK, DiagnosticStatus.ERROR), status.message
        ocv = v["ocv"]
        assert ocv == ranking[0] and "warning" not in v
        assert wait_until(lambda: viewer.count() >= 1, 5.0), "no heatmap image after the verdict"
        msg = viewer.images[0]
        H, W = images[ocv].shape[:2]
        assert msg.encoding == "rgb8" and (msg.height, msg.width) == (H, W) and msg.step == 3 * W
        # the OCV image's header: its stamp (the one the verdict reports) and its frame_id
        assert stamp_ns(msg.header.stamp) == int(v[f"stamp_{ocv}"]) and msg.header.frame_id == "camera"
        got = image_to_rgb(msg)
        assert len(np.unique(got.reshape(-1, 3), axis=0)) > 100  # a coloured map, not a flat image
        assert not np.array_equal(got, images[ocv])  # drawn over the image, not the image itself
        want = load_model(forest["bundle"]).heatmap_overlay(ocv, images[ocv])
        assert np.array_equal(got, want)

        # the verify service's verification gets its heat map too
        r = ex.call_verify()
        assert r.message.startswith(("success ", "failure ")) and " warning: " not in r.message, r.message
        assert wait_until(lambda: viewer.count() >= 2, 5.0)
        assert np.array_equal(image_to_rgb(viewer.images[1]), want)
        d = values(diagnostics_after(ex, "verify_0001", 3.0))
        assert d["publish_heatmap"] == "true" and d["heatmap_errors"] == "0"
        assert wait_until(lambda: verifier.stats["heatmaps"] == 2, 2.0)


def test_publish_heatmap_false_publishes_nothing_and_can_be_switched_on(forest):
    images = forest["images"]
    with world(forest["bundle"], images, params={"publish_heatmap": False}) as (verifier, ex, viewer):
        ex.trigger("off1")
        assert ex.wait_verdict("off1").level != DiagnosticStatus.STALE
        time.sleep(0.5)
        assert viewer.count() == 0 and verifier.stats["heatmaps"] == 0
        result = ex.set_parameter("publish_heatmap", "yes")
        assert result.successful is False and "publish_heatmap: must be true or false" in result.reason
        assert ex.set_parameter("publish_heatmap", True).successful
        ex.trigger("on1")
        ex.wait_verdict("on1")
        assert wait_until(lambda: viewer.count() == 1, 5.0), "no heatmap after publish_heatmap:=true"


def test_bad_publish_heatmap_start_value_is_refused(forest):
    with RosHarness() as h:
        with pytest.raises(ValueError, match=r"parameter 'publish_heatmap' = 'yes': must be true or false"):
            VerifierNode(context=h.context, parameter_overrides=[
                Parameter("model_dir", value=str(forest["bundle"])), Parameter("publish_heatmap", value="yes")])


def test_svm_bundle_has_no_heatmap_topic(forest, svm_bundle):
    assert not load_model(svm_bundle).has_heatmaps
    with world(svm_bundle, forest["images"]) as (verifier, ex, viewer):
        assert verifier._heatmap_pub is None and ex.count_publishers("heatmap") == 0
        ex.trigger("svm1")
        assert ex.wait_verdict("svm1").level != DiagnosticStatus.STALE
        time.sleep(0.5)
        assert viewer.count() == 0
        assert "heatmaps" not in values(diagnostics_after(ex, "svm1", 3.0))


def test_a_failing_heatmap_is_logged_and_counted_never_a_failed_verification(forest):
    with world(forest["bundle"], forest["images"]) as (verifier, ex, viewer):
        def boom(*args, **kw):
            raise RuntimeError("boom")

        verifier.model.heatmap_overlay = boom  # the instance's, this node only
        for trial in ("e1", "e2"):  # the second runs: the failed drawing ended the first verification
            ex.trigger(trial)
            assert ex.wait_verdict(trial).level != DiagnosticStatus.STALE
            assert wait_until(lambda: verifier.stats["heatmap_errors"] == int(trial[1]), 3.0)
        d = values(diagnostics_after(ex, "e2", 3.0))
        assert d["heatmap_errors"] == "2" and d["last_heatmap_error"] == "trial e2: RuntimeError: boom"
        assert viewer.count() == 0


def test_the_verdict_and_the_verify_answer_do_not_wait_for_the_heatmap(forest):
    with world(forest["bundle"], forest["images"]) as (verifier, ex, viewer):
        draw = verifier.model.heatmap_overlay

        def slow(*args, **kw):
            time.sleep(1.5)
            return draw(*args, **kw)

        verifier.model.heatmap_overlay = slow
        t = time.monotonic()
        r = ex.call_verify(10.0)
        answered = time.monotonic() - t
        assert r.message.startswith(("success ", "failure ")), r.message
        assert answered < 1.2, f"the verify answer took {answered:.2f} s: it waited for the heat map"
        assert wait_until(lambda: viewer.count() == 1, 5.0)
        assert viewer.times[0] - t >= 1.5
        ex.trigger("after")  # the next verification runs once the heat map is out
        assert ex.wait_verdict("after").level != DiagnosticStatus.STALE


# ----------------------------------------------------------------------------- alignment warnings
def test_an_alignment_warning_reaches_the_verdict(forest):
    images, ocv = forest["images"], forest["ranking"][0]
    H, W = images[ocv].shape[:2]
    needle = f"{ocv}: the image was not aligned to the training reference (ECC did not converge"
    with world(forest["aligned"], images) as (verifier, ex, viewer):
        ex.trigger("al1")
        status = ex.wait_verdict("al1")
        v = values(status)
        # the detector still judged the (unaligned) image: outcome and level stand, the warning is on it
        assert status.level in (DiagnosticStatus.OK, DiagnosticStatus.ERROR) and v["ocv"] == ocv
        assert status.message == v["outcome"]
        assert v["warning"].startswith(needle), v["warning"]
        d = diagnostics_after(ex, "al1", 3.0)
        assert d.level == DiagnosticStatus.WARN and d.message.startswith("last verdict carried a warning: " + needle)
        assert values(d)["warnings"] == "1" and values(d)["last_warning"] == v["warning"]
        r = ex.call_verify()
        assert f" warning: {needle}" in r.message and r.message.startswith(v["outcome"] + " "), r.message
        # the heat map is drawn on the crop the detector saw (here the whole, unaligned image)
        assert wait_until(lambda: viewer.count() >= 1, 5.0)
        assert (viewer.images[0].height, viewer.images[0].width) == (H, W)
