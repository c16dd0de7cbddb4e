"""The task-executive client: ``parse_verify_message`` (the inverse of ``Verdict.message``) and the
py_trees behaviour ``viewsel_ros.executive.VerifyOutcome``, ticked in a real tree against the real
``sim_rig`` and verifier nodes over DDS (private rclpy contexts, executors in threads), against fake
``verify`` servers for the faults, and without py_trees (the import error).

The py_trees tests skip where py_trees is not installed (``pip install -r requirements/test.txt``);
the live ones also where MuJoCo cannot render offscreen.
"""

from __future__ import annotations

import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from rcl_interfaces.srv import SetParameters
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_srvs.srv import Trigger

from viewsel_ros.errors import ContractError
from viewsel_ros.runtime.verify import ERROR, OK, STALE, WARN, Verdict, parse_verify_message, verify_answer

sys.path.insert(0, str(Path(__file__).resolve().parent))
from rigs import Executive, RosHarness, node_env, values, wait_until  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


# =========================================================================== parse_verify_message
#: one verdict of every level and shape the verifier produces (the real class makes the messages)
VERDICTS = [
    Verdict("t1", OK, "success", 0.97149, "active", iov="view_18", ocv="view_03", views_used=["view_03"]),
    Verdict("t2", ERROR, "failure", 0.5, "static", ocv="view_14",
            warning="view_14: the image was not aligned to the training reference (ECC did not converge)"),
    Verdict("t3", ERROR, "rim", 0.0004, "active", iov="view_02", ocv="view_02",
            warning="view_02: image 640x480 differs from the trained size 320x240; resized to it, as training does; "
                    "view_05: the image was not aligned (correlation 0.31 < 0.5)"),
    Verdict("t4", WARN, "success", 0.6, "static", ocv="view_14",
            reason="confidence 0.600 < min_confidence 0.700 after 2 view(s)"),
    Verdict("t5", WARN, "success", 0.81234, "active", iov="view_18", ocv="view_03",
            reason="uncertain: success confidence 0.812 < success threshold 0.93 (max_miss_rate 0.05) after 3 view(s); "
                   "certified for budget 3", warning="view_03: the image was not aligned to the training reference (x)"),
    Verdict("t6", STALE, "", 0.0, "active",
            reason="no view gave a usable image: view_18: unreachable: the pose service answered an empty plan; "
                   "view_03: no image within 2 s (0 arrived)"),
    Verdict("t7", STALE, "", 0.0, "static", reason="rejected: busy with trial sim_0004 (trial verify_0002 is queued)"),
    Verdict("t8", STALE, "", 0.0, "static", reason=""),
]


@pytest.mark.parametrize("verdict", VERDICTS, ids=lambda v: f"{v.level}-{v.trial}")
def test_parse_verify_message_inverts_the_verdict_message(verdict: Verdict) -> None:
    """Both what the verifier answers (``verify_answer``: the message, then `` trial=<id>``) and the bare
    ``Verdict.message``."""
    kind = {OK: "verdict", ERROR: "verdict", WARN: "abstain", STALE: "stale"}[verdict.level]
    want = {
        "kind": kind,
        "outcome": verdict.outcome if kind == "verdict" else None,
        "iov": (verdict.iov or None) if kind != "stale" else None,
        "ocv": (verdict.ocv or None) if kind != "stale" else None,
        "confidence": round(verdict.confidence, 3) if kind != "stale" else None,
        "reason": verdict.reason if kind != "verdict" else None,
        "warning": (verdict.warning or None) if kind != "stale" else None,
    }
    assert parse_verify_message(verify_answer(verdict)) == {**want, "trial": verdict.trial}
    assert parse_verify_message(verdict.message) == {**want, "trial": None}


BAD_MESSAGES = [
    ("", "not one of the verifier's answer forms"),
    ("success", "not one of the verifier's answer forms"),
    ("success iov=view_1 ocv=view_2", "not one of the verifier's answer forms"),
    ("success iov=view_1 ocv=view_2 confidence=0.9 and more", "not one of the verifier's answer forms"),
    ("success iov=view_1 ocv=view_2 confidence=high", "confidence 'high' is not a number"),
    ("success trial=sim_0001", "not one of the verifier's answer forms"),
    ("abstain: iov=- ocv=view_2 confidence=0.4 (confidence too low", "the abstain reason is not closed by ')'"),
    ("abstain: confidence 0.4 < 0.7", "an abstain answer without 'iov=.. ocv=.. confidence=.. (reason)'"),
    ("stale:no space", "not one of the verifier's answer forms"),
    ("line one\nline two", "not one of the verifier's answer forms"),
    (None, "not a string but NoneType"),
]


@pytest.mark.parametrize("message,problem", BAD_MESSAGES)
def test_parse_verify_message_refuses_other_messages_naming_them_and_the_forms(message: Any, problem: str) -> None:
    with pytest.raises(ContractError) as err:
        parse_verify_message(message)
    text = str(err.value)
    assert "\n" not in text
    assert text.startswith(f"verify answer {message!r}: {problem}; expected "), text
    assert ("'<outcome> iov=<v> ocv=<v> confidence=<c>[ warning: <text>]', "
            "'abstain: iov=<v> ocv=<v> confidence=<c> (<reason>)[ warning: <text>]' or 'stale: <reason>'") in text
    assert "(fix: pass the message of the verifier's verify answer" in text


# =========================================================================== py_trees
@pytest.fixture()
def pt() -> Any:
    """py_trees (skips without it), with an empty blackboard before and after the test."""
    py_trees = pytest.importorskip("py_trees", reason="py_trees is not installed (pip install -r requirements/test.txt)")
    py_trees.blackboard.Blackboard.clear()
    yield py_trees
    py_trees.blackboard.Blackboard.clear()


def tick_until_done(tree: Any, behaviour: Any, timeout_s: float = 20.0, period_s: float = 0.01) -> list[Any]:
    """Tick ``tree`` from this thread until ``behaviour`` is SUCCESS or FAILURE; the statuses seen."""
    from py_trees.common import Status

    seen = []
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        tree.tick()
        seen.append(behaviour.status)
        if behaviour.status in (Status.SUCCESS, Status.FAILURE):
            return seen
        time.sleep(period_s)
    raise AssertionError(f"{behaviour.name} did not finish within {timeout_s} s (last {seen[-1:]})")


class FakeVerifier(Node):
    """A ``verify`` server that answers ``message`` after ``delay_s`` (without blocking its executor)."""

    def __init__(self, *, context: Any, namespace: str, message: str = "", success: bool = False,
                 delay_s: float = 0.0) -> None:
        from rclpy.callback_groups import ReentrantCallbackGroup

        super().__init__("fake_verifier", namespace=namespace, context=context)
        self.message, self.success, self.delay_s = message, success, delay_s
        self.requests = 0
        self.answered = 0
        self._group = ReentrantCallbackGroup()
        self.create_service(Trigger, "verify", self._on_verify, callback_group=self._group)

    async def _on_verify(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        from viewsel_ros.nodes.ros import sleep

        self.requests += 1
        if self.delay_s > 0:
            await sleep(self, self.delay_s, self._group)
        response.success, response.message = self.success, self.message
        self.answered += 1
        return response


def make_tree(pt: Any, behaviour: Any) -> Any:
    tree = pt.trees.BehaviourTree(pt.composites.Sequence("root", memory=True, children=[behaviour]))
    tree.setup()
    return tree


def test_no_answer_within_timeout_s_fails_with_the_timeout_and_cancels_the_call(pt: Any) -> None:
    from py_trees.common import Status

    from viewsel_ros.executive import VerifyOutcome

    with RosHarness() as h:
        server = FakeVerifier(context=h.context, namespace="slow", message="success iov=- ocv=v confidence=0.900",
                              success=True, delay_s=3.0)
        node = Node("bt", context=h.context)
        h.spin(server)
        h.spin(node)
        verify = VerifyOutcome("verify", node, service="/slow/verify", timeout_s=0.5)
        tree = make_tree(pt, verify)
        t0 = time.monotonic()
        seen = tick_until_done(tree, verify)
        elapsed = time.monotonic() - t0
        assert seen[-1] == Status.FAILURE and set(seen[:-1]) == {Status.RUNNING}, seen
        assert elapsed >= 0.5, "no timeout before timeout_s"
        reader = pt.blackboard.Client(name="reader")
        reader.register_key("viewsel_verdict", access=pt.common.Access.READ)
        got = reader.get("viewsel_verdict")
        assert got == verify.verdict
        assert got == {"outcome": None, "confidence": None, "iov": None, "ocv": None, "views": None,
                       "reason": "timeout after 0.5 s", "trial": None, "kind": "timeout", "success": False,
                       "level": None, "warning": None, "message": None}
        assert verify.feedback_message == "timeout after 0.5 s"
        assert verify.pending is None and server.requests == 1
        # the late answer (3 s) is dropped: the behaviour and the blackboard keep the timeout
        assert wait_until(lambda: server.answered == 1, 10.0)
        time.sleep(0.2)
        assert verify.status == Status.FAILURE and reader.get("viewsel_verdict")["kind"] == "timeout"

        # halted by the tree while the call runs: terminate() cancels it
        tree.tick()
        assert verify.status == Status.RUNNING and wait_until(lambda: server.requests == 2, 10.0)
        future = verify.pending
        assert future is not None and not future.done()
        tree.root.stop(Status.INVALID)  # what a higher-priority branch does to a running one
        assert verify.status == Status.INVALID and verify.pending is None and future.cancelled()
        tree.shutdown()
        assert verify.client is None
        assert not h.errors, "\n".join(h.errors)


def test_a_missing_service_and_an_answer_that_is_no_verdict_fail_with_the_reason(pt: Any) -> None:
    from py_trees.common import Status

    from viewsel_ros.executive import VerifyOutcome

    with RosHarness() as h:
        server = FakeVerifier(context=h.context, namespace="garbled", message="yes", success=True, delay_s=0.0)
        node = Node("bt", context=h.context)
        h.spin(server)
        h.spin(node)
        nobody = VerifyOutcome("nobody", node, service="/nobody/verify", server_wait_s=0.3, blackboard_key="a")
        garbled = VerifyOutcome("garbled", node, service="/garbled/verify", blackboard_key="b")
        assert garbled.verdict_topic == "/garbled/verdict" and nobody.verdict_topic == "/nobody/verdict"
        tree = make_tree(pt, nobody)
        t0 = time.monotonic()
        assert tick_until_done(tree, nobody)[-1] == Status.FAILURE
        assert time.monotonic() - t0 >= 0.3
        assert nobody.verdict["kind"] == "unavailable" and nobody.verdict["reason"] == (
            "service /nobody/verify not available within 0.3 s (is the verifier running and active?)")
        tree = make_tree(pt, garbled)
        assert wait_until(garbled.client.service_is_ready, 10.0)
        assert tick_until_done(tree, garbled)[-1] == Status.FAILURE and server.requests == 1
        got = garbled.verdict
        assert got["kind"] == "error" and got["message"] == "yes" and not got["success"]
        with pytest.raises(ContractError) as err:
            parse_verify_message("yes")
        assert got["reason"] == str(err.value) and got["reason"].startswith("verify answer 'yes': not one of")
        assert not h.errors, "\n".join(h.errors)


def test_bad_arguments_are_refused_with_the_reason(pt: Any) -> None:
    from viewsel_ros.errors import ConfigError
    from viewsel_ros.executive import VerifyOutcome

    cases = [({"timeout_s": 0}, "VerifyOutcome 'v' timeout_s: must be a finite number of seconds > 0, got 0 "
                                "(fix: e.g. timeout_s=60.0)"),
             ({"timeout_s": float("inf")}, "VerifyOutcome 'v' timeout_s: must be a finite number of seconds > 0, "
                                           "got inf (fix: e.g. timeout_s=60.0)"),
             ({"server_wait_s": -1}, "VerifyOutcome 'v' server_wait_s: must be a finite number of seconds >= 0, "
                                     "got -1 (fix: e.g. server_wait_s=1.0)"),
             ({"service": ""}, "VerifyOutcome 'v' service: must name the verify service, got '' "
                               "(fix: e.g. service='verify' or '/robot/verify')"),
             ({"blackboard_key": "/"}, "VerifyOutcome 'v' blackboard_key: must be a non-empty key, got '/' "
                                       "(fix: e.g. blackboard_key='viewsel_verdict')")]
    for kwargs, message in cases:
        with pytest.raises(ConfigError) as err:
            VerifyOutcome("v", None, **kwargs)
        assert str(err.value) == message
    tree = pt.trees.BehaviourTree(VerifyOutcome("v", None))
    with pytest.raises(ConfigError) as err:
        tree.setup()
    assert str(err.value) == ("VerifyOutcome 'v': has no rclpy node to call the verifier from "
                              "(fix: pass node= to VerifyOutcome, or tree.setup(node=node))")


def test_without_py_trees_the_import_says_how_to_get_it_and_the_core_does_not_need_it() -> None:
    code = ("import sys\nsys.modules['py_trees'] = None\n"
            "import viewsel_ros.runtime.verify, viewsel_ros.nodes.verifier, viewsel_ros.cli.main, viewsel_ros.bundle\n"
            "print('core imported')\n"
            "try:\n    import viewsel_ros.executive\nexcept ImportError as exc:\n"
            "    print('ImportError', exc.name, repr(str(exc)))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=node_env(), timeout=120)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert lines[0] == "core imported", out.stdout
    assert lines[1] == ("ImportError py_trees 'viewsel_ros.executive: needs py_trees, which cannot be imported "
                        "(ModuleNotFoundError: import of py_trees halted; None in sys.modules) (fix: pip install "
                        "py_trees, or on ROS 2 Jazzy sudo apt install ros-jazzy-py-trees, rosdep key py_trees)'"), lines


# =========================================================================== live: sim_rig + verifier
#: live trials scored against the bundle's own nested CV figure
LIVE_TRIALS = 60
#: the live verifier's fallback budget (active+fallback, at most 3 views per verification)
LIVE_MAX_VIEWS = 3

# the bundle: conftest.sim_bundle (shared with test_sim_rig)


def run_trial_behaviour(pt: Any, node: Node) -> Any:
    """An action for the tree: one fresh physics trial through the sim rig's ``run_trial`` service
    (asynchronous: RUNNING until it answers); ``trial`` = ``{"trial", "truth"}`` of the answer."""

    class _RunTrial(pt.behaviour.Behaviour):
        def __init__(self) -> None:
            super().__init__("run_trial")
            self.client = node.create_client(Trigger, "run_trial")
            self.future: Any = None
            self.trial: dict[str, str] = {}

        def initialise(self) -> None:
            self.future = self.client.call_async(Trigger.Request())

        def update(self) -> Any:
            if not self.future.done():
                return pt.common.Status.RUNNING
            reply = self.future.result()
            self.trial = dict(kv.split("=", 1) for kv in reply.message.split() if "=" in kv)
            return pt.common.Status.SUCCESS if reply.success else pt.common.Status.FAILURE

    return _RunTrial()


def set_parameter(node: Node, target: str, name: str, value: Any) -> None:
    client = node.create_client(SetParameters, f"{target}/set_parameters")
    assert client.wait_for_service(timeout_sec=10.0), f"no parameter service on {target}"
    done = threading.Event()
    future = client.call_async(SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()]))
    future.add_done_callback(lambda _: done.set())
    assert done.wait(10.0) and future.result().results[0].successful, (target, name, value)
    node.destroy_client(client)


class TimerTickedTree:
    """The production pattern: a timer of the executive's node ticks the tree (Sequence of
    run_trial then VerifyOutcome) in its executor; each finished run is recorded."""

    def __init__(self, pt: Any, node: Node, **verify_kw: Any) -> None:
        from viewsel_ros.executive import VerifyOutcome

        self.pt = pt
        self.run = run_trial_behaviour(pt, node)
        self.verify = VerifyOutcome("verify", node, **verify_kw)
        self.root = pt.composites.Sequence("trial then verify", memory=True, children=[self.run, self.verify])
        self.tree = pt.trees.BehaviourTree(self.root)
        self.tree.setup()
        self.reader = pt.blackboard.Client(name="test_reader")
        self.reader.register_key(self.verify.blackboard_key, access=pt.common.Access.READ)
        self.results: list[dict[str, Any]] = []
        self.remaining = 0
        self.cond = threading.Condition()
        self._verify_t0 = 0.0
        self.timer = node.create_timer(0.02, self._tick)

    def _tick(self) -> None:
        with self.cond:
            if self.remaining <= 0:
                return
        running = self.verify.status == self.pt.common.Status.RUNNING
        self.tree.tick()
        if not running and self.verify.status == self.pt.common.Status.RUNNING:
            self._verify_t0 = time.monotonic()  # the tick that sent the verify call
        if self.root.status in (self.pt.common.Status.SUCCESS, self.pt.common.Status.FAILURE):
            with self.cond:
                self.results.append({"run": self.run.status, "verify": self.verify.status,
                                     "trial": dict(self.run.trial), "verdict": self.reader.get(self.verify.blackboard_key),
                                     "own": self.verify.verdict, "tree_s": time.monotonic() - self._verify_t0})
                self.remaining -= 1
                self.cond.notify_all()

    def go(self, n: int, timeout_s: float) -> list[dict[str, Any]]:
        with self.cond:
            start = len(self.results)
            self.remaining = n
            assert self.cond.wait_for(lambda: len(self.results) >= start + n, timeout_s), (
                f"{len(self.results) - start} of {n} runs finished within {timeout_s} s")
            return self.results[start:]


def check_against_the_topic(r: dict[str, Any], ex: Executive, success_class: str) -> tuple[DiagnosticStatus, dict]:
    """The behaviour's status and blackboard verdict agree with the verifier's verdict on the topic."""
    from py_trees.common import Status

    bb = r["verdict"]
    assert bb == r["own"] and r["run"] == Status.SUCCESS, r
    assert bb["trial"] and bb["trial"].startswith("verify_"), bb  # the verify call's own verification
    status = ex.wait_verdict(bb["trial"], 10.0)
    v = values(status)
    level = {DiagnosticStatus.OK: OK, DiagnosticStatus.ERROR: ERROR, DiagnosticStatus.WARN: WARN,
             DiagnosticStatus.STALE: STALE}[status.level]
    assert bb["level"] == level and bb["views"] == [x for x in v["views_used"].split(",") if x], (bb, v)
    assert bb["iov"] == (v["iov"] or None) and bb["ocv"] == (v["ocv"] or None), (bb, v)
    assert (r["verify"] == Status.SUCCESS) == (level == OK) == bb["success"], (r, v)
    if level in (OK, ERROR):
        assert bb["kind"] == "verdict" and bb["outcome"] == v["outcome"] == status.message and bb["reason"] is None
        assert (bb["outcome"] == success_class) == bb["success"]
        assert abs(bb["confidence"] - float(v["confidence"])) <= 0.0006
    else:
        assert bb["kind"] == {WARN: "abstain", STALE: "stale"}[level] and bb["outcome"] is None
        assert bb["reason"] == status.message == v["reason"], (bb, v)
    return status, v


def test_a_behaviour_tree_verifies_live_sim_trials_through_the_verifier(pt: Any, sim_bundle: Path) -> None:
    from rigs import chance_passes, fewest_right, nested_accuracy

    from viewsel_ros.bundle import Bundle
    from viewsel_ros.nodes.sim_rig import SimRigNode
    from viewsel_ros.nodes.verifier import VerifierNode

    bundle = Bundle.load(sim_bundle)
    with RosHarness() as h:
        # the rig's trigger goes to another topic: each verification is the behaviour's verify call (today a
        # task_done and a verify of one trial are two verifications: test_verify_after_task_done_... below)
        rig = h.own(SimRigNode(context=h.context, parameter_overrides=[
            Parameter("seed", value=2), Parameter("trigger_topic", value="sim_task_done")]))
        verifier = h.own(VerifierNode(context=h.context, parameter_overrides=[
            Parameter("model_dir", value=str(sim_bundle)), Parameter("camera_topic", value="camera/image"),
            Parameter("mode", value="active"), Parameter("max_views", value=LIVE_MAX_VIEWS),
            Parameter("pose_timeout_s", value=3.0), Parameter("image_timeout_s", value=1.0)]))
        ex = Executive(context=h.context)
        truths: dict[str, DiagnosticStatus] = {}
        from viewsel_ros.nodes.ros import EVENT_QOS

        ex.create_subscription(DiagnosticStatus, "truth", lambda m: truths.__setitem__(m.name, m), EVENT_QOS)
        bt = Node("bt_executive", context=h.context)
        runner = TimerTickedTree(pt, bt, timeout_s=60.0)
        h.spin(rig, verifier)
        h.spin(ex)
        h.spin(bt)
        ex.wait_connected(cameras=[rig._pub_image])
        assert wait_until(runner.run.client.service_is_ready, 10.0) and wait_until(
            lambda: runner.verify.client.service_is_ready() and bt.count_publishers("verdict") > 0, 10.0)

        rows, timing = [], []
        for r in runner.go(LIVE_TRIALS, timeout_s=LIVE_TRIALS * 5.0):
            status, v = check_against_the_topic(r, ex, bundle.success_class)
            assert status.level in (DiagnosticStatus.OK, DiagnosticStatus.ERROR), status.message
            trial, truth = r["trial"]["trial"], r["trial"]["truth"]
            assert wait_until(lambda: f"viewsel_sim/{trial}" in truths, 5.0), f"no truth for {trial}"
            assert truths[f"viewsel_sim/{trial}"].message == truth
            rows.append((trial, truth, r["verdict"]["outcome"], r["verify"].value, r["verdict"]["trial"],
                         ",".join(r["verdict"]["views"])))
            timing.append((float(v["latency_ms"]), float(v["wait_ms"]), float(v["model_ms"]), 1000 * r["tree_s"]))
        assert [t for t, *_ in rows] == [f"sim_{i:04d}" for i in range(LIVE_TRIALS)]
        # one verification per call: every verdict on the topic is a verify call's, none is the rig's trigger's
        assert sorted(s.name for s in ex.verdicts) == sorted(f"viewsel/{r[4]}" for r in rows)
        assert verifier.stats["verifications"] == LIVE_TRIALS

        # STALE through the real verifier: the rig refuses every pose (a 1 mm workspace)
        set_parameter(ex, "/viewsel_sim_rig", "workspace_radius_m", 0.001)
        (r,) = runner.go(1, timeout_s=60.0)
        status, v = check_against_the_topic(r, ex, bundle.success_class)
        assert r["verdict"]["kind"] == "stale" and r["verdict"]["views"] == []
        assert r["verdict"]["reason"].startswith("no view gave a usable image: ") and "unreachable" in v["faults"]
        set_parameter(ex, "/viewsel_sim_rig", "workspace_radius_m", 0.0)

        # abstain (WARN) through the real verifier: min_confidence 1 leaves almost no verdict standing
        set_parameter(ex, "/viewsel_verifier", "min_confidence", 1.0)
        abstained = 0
        for r in runner.go(3, timeout_s=60.0):
            status, v = check_against_the_topic(r, ex, bundle.success_class)
            if status.level == DiagnosticStatus.WARN:
                abstained += 1
                assert r["verdict"]["reason"].startswith("confidence ") and "< min_confidence 1.000" in r["verdict"]["reason"]
                assert r["verdict"]["confidence"] is not None and r["verdict"]["views"]
        assert abstained >= 1
        runner.tree.shutdown()
        assert not h.errors, "a spin thread died:\n" + "\n".join(h.errors)

    right = sum(truth == outcome for _, truth, outcome, *_ in rows)
    print("\nbehaviour tree, live: " + "; ".join(f"{t} truth={a} verdict={b} {s} ({vt}: {vs})"
                                                for t, a, b, s, vt, vs in rows) + f"; {right}/{len(rows)} right")
    # figures for the README (printed, never asserted): the verifier's latency, its waiting and model parts,
    # and call -> result as the tree sees it (20 ms tick), median and 95th percentile
    import numpy as np

    cols = np.array(timing)
    print("ms p50 / p95: " + ", ".join(f"{name} {np.percentile(cols[:, i], 50):.0f} / {np.percentile(cols[:, i], 95):.0f}"
                                       for i, name in enumerate(("latency", "wait", "model", "tree"))))
    assert {truth for _, truth, *_ in rows} == {"success", "failure"}
    # How many must be right: as in test_sim_rig's live run, `train`'s nested CV accuracy p of this very
    # configuration (active, fallback budget LIVE_MAX_VIEWS), read from the manifest, is the chance that a
    # live trial (a new draw of the same generator) is judged right, so the number right of n live trials is
    # ~ Binomial(n, p); fewest_right requires the largest k with P(Binomial(n, p) < k) <= 1e-3 (p with half
    # a trial added to each side, see rigs.fewest_right).
    p, trials = nested_accuracy(bundle, "active", LIVE_MAX_VIEWS)
    need = fewest_right(len(rows), p, trials)
    assert chance_passes(len(rows), need) < 0.01, f"nested accuracy {p:.3f}: a bound of {need} means nothing"
    assert right >= need, (f"{right}/{len(rows)} live verdicts right; nested CV {p:.3f} on {trials} trials "
                           f"makes fewer than {need} a 1e-3 event")


def test_verify_after_task_done_reuses_that_trials_id_and_its_single_verification(pt: Any, sim_bundle: Path) -> None:
    """The trial id round trip: the rig publishes ``task_done`` (trial ``sim_NNNN``) and the tree calls
    ``verify`` right after it, within the verifier's ``pair_window_s``: the answer is that trial's one
    verification (its id on the blackboard, one verdict per trial on the topic); a ``verify`` call
    with no ``task_done`` before it (after the window) is a verification of its own (``verify_NNNN``)."""
    from py_trees.common import Status

    from viewsel_ros.nodes.sim_rig import SimRigNode
    from viewsel_ros.nodes.verifier import VerifierNode

    trials = 10
    with RosHarness() as h:
        rig = h.own(SimRigNode(context=h.context, parameter_overrides=[Parameter("seed", value=2)]))
        verifier = h.own(VerifierNode(context=h.context, parameter_overrides=[
            Parameter("model_dir", value=str(sim_bundle)), Parameter("camera_topic", value="camera/image"),
            Parameter("mode", value="active"), Parameter("max_views", value=LIVE_MAX_VIEWS),
            Parameter("pose_timeout_s", value=3.0), Parameter("image_timeout_s", value=1.0)]))
        window = float(verifier.get_parameter("pair_window_s").value)
        assert window > 0
        ex = Executive(context=h.context)
        bt = Node("bt_executive", context=h.context)
        runner = TimerTickedTree(pt, bt, timeout_s=60.0, verdict_lookback_s=window)
        h.spin(rig, verifier)
        h.spin(ex)
        h.spin(bt)
        ex.wait_connected(cameras=[rig._pub_image])
        assert wait_until(lambda: runner.verify.client.service_is_ready(), 10.0)
        for r in runner.go(trials, timeout_s=trials * 5.0):
            bb = r["verdict"]
            assert r["run"] == Status.SUCCESS and bb["trial"] == r["trial"]["trial"], (bb, r["trial"])
            status = ex.wait_verdict(bb["trial"], 10.0)
            assert bb["views"] == [x for x in values(status)["views_used"].split(",") if x]
            assert (r["verify"] == Status.SUCCESS) == (status.level == DiagnosticStatus.OK)
        names = [s.name for s in ex.verdicts]
        assert names == [f"viewsel/sim_{i:04d}" for i in range(trials)], "one verification per trial, none of verify"
        assert verifier.stats["verifications"] == trials and verifier.stats["paired"] == trials
        # outside the window: a verify call is a verification of its own
        time.sleep(window + 0.5)
        from viewsel_ros.executive import VerifyOutcome

        verify = VerifyOutcome("alone", bt, timeout_s=60.0, blackboard_key="alone")
        tick_until_done(make_tree(pt, verify), verify, timeout_s=30.0)
        assert verify.verdict["trial"].startswith("verify_") and verifier.stats["verifications"] == trials + 1
        assert not h.errors, "a spin thread died:\n" + "\n".join(h.errors)
