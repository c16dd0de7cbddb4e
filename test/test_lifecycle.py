"""The managed verifier over real DDS: every lifecycle transition driven through the standard
``lifecycle_msgs`` services (``~/change_state``, ``~/get_state``) from a client node, what each state
leaves on the graph (camera subscriptions, ``verify``, ``task_done``), a failed configure and its
reason (``/rosout``, ``/diagnostics``), a bundle swap in one process, and the ``task_done`` /
``verify`` pairing of ``pair_window_s``. Real bundles (trained from a drawn-rig bag), the real ONNX
backbone, real rclpy nodes in in-process executors with a private context (test/rigs.py)."""

from __future__ import annotations

import dataclasses
import gc
import sys
import threading
import time
import weakref
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rcl_interfaces.msg import Log
from rclpy.lifecycle import TransitionCallbackReturn
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from viewsel_ros.bundle import load_model
from viewsel_ros.cli.main import main as cli_main
from viewsel_ros.nodes.verifier import DEFAULT_PAIR_WINDOW_S, VerifierNode
from viewsel_ros.runtime.verify import parse_verify_message
from viewsel_ros.sim.drawn.rig import DrawnRig, default_views, write_drawn_bag

sys.path.insert(0, str(Path(__file__).resolve().parent))
from rigs import (Executive, FixedRigCamera, MovingCamera, RosHarness, Scene, call_service, diagnostics_of,  # noqa: E402
                  values, wait_until)

TARGET = "/viewsel_verifier"
TRIALS = 24
VIEWS = default_views(n_rings=1, per_ring=4, generic=True)  # 5 views
SUBSET = 2  # bundle "b" is trained on the views from the third on: 3 of the 5


# ----------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def bundles(tmp_path_factory):
    """Two bundles `viewsel train` wrote from one drawn-rig bag: "a" on all 5 views, "b" on 3 of them
    (another views file), so their rankings and camera topics differ."""
    base = tmp_path_factory.mktemp("lifecycle")
    config, _ = write_drawn_bag(base / "bag", trials=TRIALS, seed=3, views=VIEWS)
    config.save(base / "views_a.yaml")
    dataclasses.replace(config, views=config.views[SUBSET:]).save(base / "views_b.yaml")
    out = {"config": config}
    for name in ("a", "b"):
        assert cli_main(["train", str(base / "bag"), "--views", str(base / f"views_{name}.yaml"),
                         "--out", str(base / name), "--folds", "3", "--repeats", "1",
                         "--cache", str(base / "cache")]) == 0
        out[name] = base / name
    return out


@pytest.fixture(scope="module")
def scenes(bundles):
    """A success and a failure trial (no occluders) that every view of both bundles judges right, so
    each verdict's outcome is known in advance."""
    models = [load_model(bundles["a"]), load_model(bundles["b"])]
    rig = DrawnRig(VIEWS, occlusion_rate=0.0, seed=99)
    found: dict[str, dict[str, np.ndarray]] = {}
    for _ in range(80):
        state, images = rig.trial()
        if state.label not in found and all(m.classify(v, images[v]).outcome == state.label
                                            for m in models for v in m.views):
            found[state.label] = images
        if len(found) == 2:
            return found
    pytest.fail(f"no clean trials for {sorted({'success', 'failure'} - set(found))} in 80 draws")


# ----------------------------------------------------------------------------- the lifecycle client
class LifecycleClient(Node):
    """What ``ros2 lifecycle`` does, as a node: ``~/change_state`` and ``~/get_state`` of the verifier,
    and the verifier's log lines from ``/rosout``."""

    def __init__(self, *, context: Any, target: str = TARGET) -> None:
        super().__init__("lifecycle_client", context=context)
        self.change_client = self.create_client(ChangeState, f"{target}/change_state")
        self.state_client = self.create_client(GetState, f"{target}/get_state")
        self._lock = threading.Lock()
        self.logs: list[Log] = []
        rosout_qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                                durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.create_subscription(Log, "/rosout", self._on_log, rosout_qos)

    def _on_log(self, msg: Log) -> None:
        with self._lock:
            self.logs.append(msg)

    def wait_ready(self, timeout: float = 10.0) -> None:
        assert wait_until(lambda: self.change_client.service_is_ready() and self.state_client.service_is_ready(),
                          timeout), "the verifier's lifecycle services were not discovered"

    def set(self, label: str, timeout: float = 30.0) -> bool:
        """``ros2 lifecycle set <node> <label>``: whether the transition succeeded."""
        return bool(call_service(self.change_client, ChangeState.Request(transition=Transition(label=label)),
                          timeout).success)

    def state(self) -> str:
        return str(call_service(self.state_client, GetState.Request(), 10.0).current_state.label)

    def errors_logged(self, needle: str, timeout: float = 5.0) -> list[str]:
        def found() -> list[str]:
            with self._lock:
                return [m.msg for m in self.logs if m.name == "viewsel_verifier" and m.level == Log.ERROR
                        and needle in m.msg]
        return wait_until(found, timeout) or []


def _verifier_subscribes(node: Node, topic: str) -> bool:
    """Whether the graph (DDS discovery, as seen from ``node``) has a subscription of the verifier on ``topic``."""
    return any(i.node_name == "viewsel_verifier" for i in node.get_subscriptions_info_by_topic(topic))


def _eventually(predicate: Any, timeout: float = 5.0) -> bool:
    """Wait for the graph to say ``predicate`` (discovery is asynchronous)."""
    return bool(wait_until(predicate, timeout, interval=0.05))


def _no_verdict(ex: Executive, trial: str, wait_s: float = 1.5) -> bool:
    time.sleep(wait_s)
    return not any(v.name == f"viewsel/{trial}" for v in ex.verdicts)


@contextmanager
def managed(bundle_dir: Path | None, images: dict[str, np.ndarray], views: Any, *, params: dict | None = None,
            rig: str = "fixed", motion_s: float = 0.05):
    """A verifier started with ``autostart`` false (unless ``params`` say otherwise), a fake rig showing
    ``images`` on every view of ``views``, an executive and a lifecycle client, spinning in separate
    executors; yields (verifier, camera, executive, lifecycle client)."""
    with RosHarness() as h:
        overrides = {"autostart": False, "image_timeout_s": 0.5, "pose_timeout_s": 2.0,
                     **({"model_dir": str(bundle_dir)} if bundle_dir is not None else {}), **(params or {})}
        if rig == "moving":
            overrides["camera_topic"] = "camera/image"
        verifier = h.own(VerifierNode(context=h.context,
                                      parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()]))
        scene = Scene(images)
        cam = (MovingCamera(views, scene, context=h.context, motion_s=motion_s) if rig == "moving"
               else FixedRigCamera(views, scene, context=h.context))
        cam.scene = scene  # what the cameras show: cam.scene.show(images) swaps it
        ex = Executive(context=h.context)
        lc = LifecycleClient(context=h.context)
        h.spin(verifier)
        h.spin(cam, ex, lc)
        lc.wait_ready()
        yield verifier, cam, ex, lc
        assert not h.errors, "a spin thread died:\n" + "\n".join(h.errors)


# ----------------------------------------------------------------------------- every transition
def test_every_transition_through_the_lifecycle_services_with_a_failed_configure_and_a_bundle_swap(
        bundles, scenes, tmp_path):
    config = bundles["config"]
    a_views, b_views = [v.name for v in config.views], [v.name for v in config.views[SUBSET:]]
    a_only_topic = config.views[0].topic  # a camera only bundle "a" has
    b_topic = config.views[SUBSET].topic  # a camera both have
    missing = tmp_path / "no_bundle"
    with managed(missing, scenes["success"], config) as (verifier, cam, ex, lc):
        # autostart false: unconfigured, nothing of the contract on the graph
        assert lc.state() == "unconfigured"
        assert not _verifier_subscribes(lc, b_topic) and not ex.verify_client.service_is_ready()
        assert ex.wait_for(lambda: diagnostics_of(ex) is not None, 3.0), "no /diagnostics before configure"
        d = diagnostics_of(ex)
        assert d.level == DiagnosticStatus.OK and d.message == "unconfigured" and values(d)["state"] == "unconfigured"

        # configure with a bad model_dir: the transition fails, the node stays unconfigured and says why
        assert lc.set("configure") is False
        assert lc.state() == "unconfigured"
        (line,) = lc.errors_logged("model bundle directory not found")
        assert line.startswith("configure failed, still unconfigured: ") and str(missing) in line and "\n" not in line
        assert ex.wait_for(lambda: diagnostics_of(ex, where=lambda s: s.level == DiagnosticStatus.ERROR), 3.0)
        d = diagnostics_of(ex, where=lambda s: s.level == DiagnosticStatus.ERROR)
        assert d.message == "unconfigured: " + values(d)["last_transition_error"]
        assert values(d)["last_transition_error"] == line.replace(", still unconfigured: ", ": ")
        assert values(d)["model_dir"] == str(missing)

        # model_dir may be changed while unconfigured; then configure -> inactive
        assert ex.set_parameter("model_dir", str(bundles["a"])).successful
        assert lc.set("configure") is True and lc.state() == "inactive"
        model_ref = weakref.ref(verifier.model)
        assert verifier.get_parameter("mode").value == load_model(bundles["a"]).default_mode  # the bundle's
        # inactive: the bundle is loaded, no camera is subscribed, no verify, no task_done
        time.sleep(0.5)  # time for a wrong subscription to be discovered, had one been made
        assert not _verifier_subscribes(lc, a_only_topic) and not _verifier_subscribes(lc, b_topic)
        assert lc.count_subscribers(b_topic) == 0 and not ex.verify_client.service_is_ready()
        assert ex.trigger_pub.get_subscription_count() == 0
        refused = ex.set_parameter("model_dir", str(bundles["b"]))
        assert refused.successful is False and "model_dir: cannot change while inactive" in refused.reason
        assert f"ros2 lifecycle set {TARGET} deactivate, then cleanup" in refused.reason

        # activate -> active: a verdict for a trial, from bundle "a"
        assert lc.set("activate") is True and lc.state() == "active"
        ex.wait_connected(cameras=list(cam.pubs.values()))
        assert _verifier_subscribes(lc, a_only_topic)
        ex.trigger("a1")
        status = ex.wait_verdict("a1")
        assert status.level == DiagnosticStatus.OK and status.message == "success"
        v = values(status)
        assert sorted(v["ranking"].split(",")) == sorted(a_views) and v["views_used"].split(",")[0] in a_views
        assert ex.set_parameter("model_dir", str(bundles["b"])).successful is False

        # deactivate -> inactive: no camera subscription, a task_done gives no verification
        assert lc.set("deactivate") is True and lc.state() == "inactive"
        assert _eventually(lambda: not _verifier_subscribes(lc, a_only_topic) and not _verifier_subscribes(lc, b_topic)
                      and not ex.verify_client.service_is_ready() and ex.trigger_pub.get_subscription_count() == 0)
        ex.trigger("while_inactive")
        assert _no_verdict(ex, "while_inactive")
        assert verifier.stats["verifications"] == 1

        # cleanup -> unconfigured: the model released, the bundle's parameters gone
        assert lc.set("cleanup") is True and lc.state() == "unconfigured"
        gc.collect()
        assert model_ref() is None, "the model is still referenced after cleanup"
        assert not verifier.has_parameter("mode") and not verifier.has_parameter("max_views")

        # the bundle swap: set model_dir to "b", configure, activate, verdicts from "b"
        assert ex.set_parameter("model_dir", str(bundles["b"])).successful
        assert lc.set("configure") is True and lc.state() == "inactive"
        assert lc.set("activate") is True and lc.state() == "active"
        b_pubs = [cam.pubs[name] for name in b_views]
        ex.wait_connected(cameras=b_pubs)
        assert _eventually(lambda: not _verifier_subscribes(lc, a_only_topic))  # a camera only "a" had
        for trial, scene, level in (("b1", "success", DiagnosticStatus.OK), ("b2", "failure", DiagnosticStatus.ERROR)):
            cam.scene.show(scenes[scene])
            time.sleep(0.25)
            ex.trigger(trial)
            status = ex.wait_verdict(trial)
            assert status.level == level and status.message == scene, status.message
            v = values(status)
            assert sorted(v["ranking"].split(",")) == sorted(b_views), v["ranking"]  # 3 views, not 5
            assert set(v["views_used"].split(",")) <= set(b_views)
        assert not any(s.name == "viewsel/while_inactive" for s in ex.verdicts)  # not queued meanwhile
        assert ex.wait_for(lambda: diagnostics_of(ex, where=lambda s: values(s).get("state") == "active"
                                                 and values(s).get("model_dir") == str(bundles["b"])), 3.0)

        # shutdown -> finalized: everything released
        assert lc.set("shutdown") is True and lc.state() == "finalized"
        assert _eventually(lambda: not _verifier_subscribes(lc, b_topic) and not ex.verify_client.service_is_ready())
        assert verifier.model is None
        assert lc.set("configure") is False and lc.state() == "finalized"  # no way back


def test_autostart_true_is_active_at_once_and_a_bad_bundle_does_not_start(bundles, scenes, tmp_path):
    with managed(bundles["a"], scenes["success"], bundles["config"], params={"autostart": True}) as (_, cam, ex, lc):
        assert lc.state() == "active"
        ex.wait_connected(cameras=list(cam.pubs.values()))
        ex.trigger("auto1")
        assert ex.wait_verdict("auto1").level == DiagnosticStatus.OK
    with RosHarness() as h:  # autostart (the default): the constructor raises what made configure fail
        with pytest.raises(Exception, match="model bundle directory not found") as err:
            VerifierNode(context=h.context, parameter_overrides=[Parameter("model_dir", value=str(tmp_path / "no"))])
        assert type(err.value).__name__ == "BundleError"
        # a bad value of a bundle parameter fails configure: at start with autostart ...
        with pytest.raises(ValueError, match=r"parameter 'max_views' = 9: must be an integer in \[0, 5\]"):
            VerifierNode(context=h.context, parameter_overrides=[Parameter("model_dir", value=str(bundles["a"])),
                                                                 Parameter("max_views", value=9)])
        # ... and, without autostart, at configure, with the same reason (the node keeps running)
        node = h.own(VerifierNode(context=h.context, parameter_overrides=[
            Parameter("model_dir", value=str(bundles["a"])), Parameter("max_views", value=9),
            Parameter("autostart", value=False)]))
        assert node.trigger_configure() == TransitionCallbackReturn.FAILURE and node.lifecycle_state == "unconfigured"
        assert node.stats["last_transition_error"] == ("configure failed: parameter 'max_views' = 9: must be an "
                                                       "integer in [0, 5]")
        assert not node.has_parameter("mode") and node.model is None  # the half-done configure undone
        # a value of a parameter every state has is still refused at construction
        with pytest.raises(ValueError, match=r"parameter 'pair_window_s' = -1.0: must be a number >= 0"):
            VerifierNode(context=h.context, parameter_overrides=[Parameter("autostart", value=False),
                                                                 Parameter("pair_window_s", value=-1.0)])


def test_deactivate_is_refused_while_a_verification_runs_and_shutdown_waits_for_it(bundles, scenes):
    # a moving camera that takes 0.8 s per move: the verification is running when the transition comes
    config = bundles["config"]
    with managed(bundles["a"], scenes["success"], config, rig="moving", motion_s=0.8,
                 params={"mode": "static", "max_views": 1}) as (verifier, cam, ex, lc):
        assert lc.set("configure") and lc.set("activate") and lc.state() == "active"
        ex.wait_connected(cameras=[cam.pub])
        ex.trigger("d1")
        assert ex.wait_for(lambda: len(ex.ocv_poses) >= 1, 5.0)  # d1 asked for its first view: it runs
        assert lc.set("deactivate") is False and lc.state() == "active"
        (line,) = lc.errors_logged("busy with trial d1")
        assert line == (f"deactivate failed, still active: deactivate {TARGET}: busy with trial d1: a verification "
                        "is never cut short (fix: deactivate again after its verdict (on 'verdict', or the verify "
                        "answer))")
        status = ex.wait_verdict("d1", 10.0)  # not cut short
        assert status.level == DiagnosticStatus.OK, status.message
        assert lc.set("deactivate") is True and lc.state() == "inactive"
        assert lc.set("activate") is True
        ex.wait_connected(cameras=[cam.pub])

        # shutdown during a verification: finalized at once, the verdict still goes out, then all is released
        n = len(ex.ocv_poses)
        ex.trigger("s1")
        assert ex.wait_for(lambda: len(ex.ocv_poses) > n, 5.0)
        assert lc.set("shutdown") is True and lc.state() == "finalized"
        status = ex.wait_verdict("s1", 10.0)
        assert status.level == DiagnosticStatus.OK, status.message
        assert _eventually(lambda: not _verifier_subscribes(lc, "/camera/image")
                      and not ex.verify_client.service_is_ready(), 5.0)
        assert wait_until(lambda: verifier.model is None, 3.0)


# ----------------------------------------------------------------------------- task_done + verify: one trial
def test_a_verify_within_pair_window_answers_with_the_task_done_trials_single_verification(bundles, scenes):
    config = bundles["config"]
    with managed(bundles["a"], scenes["success"], config, rig="moving", motion_s=0.4,
                 params={"autostart": True, "mode": "static", "max_views": 1}) as (verifier, cam, ex, _lc):
        assert verifier.get_parameter("pair_window_s").value == DEFAULT_PAIR_WINDOW_S == 2.0
        ex.wait_connected(cameras=[cam.pub])
        ex.trigger("x1")
        r = ex.call_verify(15.0)  # within 2 s of x1's task_done, while x1's verification moves the camera
        answer = parse_verify_message(r.message)
        assert answer["trial"] == "x1", r.message
        status = ex.wait_verdict("x1")
        v = values(status)
        assert r.success is (status.level == DiagnosticStatus.OK) is True
        assert answer["outcome"] == v["outcome"] and answer["ocv"] == (v["ocv"] or None)
        assert f"{answer['confidence']:.3f}" == f"{float(v['confidence']):.3f}"
        time.sleep(1.0)  # a second verification would have published by now
        assert [s.name for s in ex.verdicts] == ["viewsel/x1"], "exactly one verdict for the task_done and the verify"
        assert len(cam.requests) == 1  # and one camera move: one verification
        assert verifier.stats["verifications"] == 1 and verifier.stats["paired"] == 1

        # a task_done pairs with one verify call: a second call in the window verifies on its own
        ex.trigger("x2")
        first, second = ex.call_verify(15.0), ex.call_verify(15.0)
        assert parse_verify_message(first.message)["trial"] == "x2"
        own = parse_verify_message(second.message)["trial"]
        assert own == "verify_0001", second.message
        ex.wait_verdict(own)
        assert [s.name for s in ex.verdicts] == ["viewsel/x1", "viewsel/x2", "viewsel/verify_0001"]

        # outside the window: two triggers, two verifications
        assert ex.set_parameter("pair_window_s", 0.5).successful
        ex.trigger("y1")
        ex.wait_verdict("y1")
        time.sleep(0.6)  # the trigger came > 0.5 s ago
        late = ex.call_verify(15.0)
        assert parse_verify_message(late.message)["trial"] == "verify_0002", late.message
        ex.wait_verdict("verify_0002")
        assert [s.name for s in ex.verdicts][-2:] == ["viewsel/y1", "viewsel/verify_0002"]
        assert verifier.stats["verifications"] == 5 and verifier.stats["paired"] == 2
        assert ex.set_parameter("pair_window_s", -1.0).successful is False
