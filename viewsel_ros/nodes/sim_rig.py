"""The sim rig node: a live, physically simulated task rig (MuJoCo) with one moving camera.

It plays the robot and its camera for the live verifier on a machine without a robot: each trial
is a fresh physics run of a scene (:mod:`viewsel_ros.sim.insertion`, :mod:`viewsel_ros.sim.two_sided`),
the camera goes to ANY pose the pose service is asked for (not only the stored views) and its
images are rendered from the simulation, and the true outcome (read from the physics) is published
for scoring. To the verifier it looks like the replay rig's moving camera
(:mod:`viewsel_ros.nodes.replay_rig`): the same pose service, camera topic, trigger, outcome and
next-trial service.

Run it with ``ros2 run viewsel_ros sim_rig --ros-args --params-file config/sim_rig.yaml``,
``viewsel node sim_rig --ros-args -p scene:=insertion`` or ``python -m viewsel_ros.nodes.sim_rig``.

Parameters (read-only unless marked *runtime*; bad values are refused with the reason, at start and
on every runtime change)
    ``scene`` (``insertion`` | ``two_sided``, default ``insertion``), ``seed`` (int >= 0, default 1;
        the generator's default is 0, so by default the live trials are not the training bag's: trial
        ``i`` of a seed is the same physics whatever ran before), ``balance`` (bool, default true,
        *runtime*: aim each trial at the class that is behind so far, as the generator does; the label
        still comes from the physics), ``fine_classes`` (bool, default
        false; insertion only: outcomes ``rim``/``tilted``/``failure``/``success``), ``width`` x
        ``height`` (default 320 x 240), ``noise`` (bool, default true: the trial's Gaussian pixel noise,
        drawn once per rendered frame).
    ``camera_topic`` (default ``camera/image``): where the moving camera's images go;
        ``image_type`` (``raw`` | ``compressed``, default ``raw``), ``encoding`` (default ``""`` =
        ``rgb8`` / ``jpeg``; raw: rgb8 bgr8 rgba8 bgra8 mono8 mono16; compressed: jpeg png),
        ``camera_reliability`` (``reliable`` | ``best_effort``, default ``reliable``: matches both
        kinds of subscriber), ``camera_depth`` (int >= 1, default 5).
    ``rate_hz`` (double > 0, default 10, *runtime*): publishing rate of the current frame. A frame is
        rendered (~30-45 ms at 320x240 here, with the encoding) only when the camera moved or a trial
        ran; every publication re-stamps it with the current time.
    ``pose_service`` (default ``request_pose``): the ``nav_msgs/srv/GetPlan`` server that moves the
        camera; ``move_delay_s`` (double >= 0, default 0, *runtime*): simulated motion time (the old
        frame is published meanwhile); ``workspace_radius_m`` (double >= 0, default 0 = 1.25 x the
        distance of the farthest standard view from the world origin, *runtime*);
        ``min_clearance_m`` (double >= 0, default 0.01, *runtime*): a camera closer than this to
        (or inside) a rendered geom cannot be placed there.
    ``trigger_topic`` (default ``task_done``, relative: the verifier's ``task_done`` by default),
        ``outcome_topic`` (default ``outcome``), ``truth_topic`` (default ``truth``),
        ``trial_prefix`` (default ``sim``: trial ids ``sim_0000``, ``sim_0001``, ...).
    ``start_topic`` (default ``""`` = off): a ``std_msgs/msg/Header`` topic on which a task
        executive asks for a trial (``frame_id``, if not empty, becomes the trial id). It must not be
        ``trigger_topic``: the rig publishes that one itself after the trial (the node refuses to
        start rather than loop).
    ``autoplay`` (bool, default false, *runtime*): run a trial every ``period_s`` (double > 0,
        default 2, *runtime*) seconds.

Services
    ``run_trial`` and ``next_trial`` (the replay rig's name; the same callback),
    ``std_srvs/srv/Trigger``: run a fresh trial now: simulate it (~10-15 ms), render the camera's
    current pose (~40 ms), publish the trigger, the outcome and the truth. ``message`` =
    ``trial=<id> truth=<class> index=<n>`` (as the replay rig's; ``n`` counts the trials from 0).
    ``pose_service`` (``nav_msgs/srv/GetPlan``): ``goal`` = the camera pose (PoseStamped, REP-103
    camera body: x forward, y left, z up) in frame ``world`` (or an empty frame). ``start`` and
    ``tolerance`` are ignored: the simulated arm reaches any pose exactly. Unreachable → an empty plan
    and the camera stays: a non-finite value, a quaternion whose norm is not 1 (± 1e-3), another
    frame, a position farther than the workspace radius from the world origin, or a camera inside (or
    closer than ``min_clearance_m`` to) a rendered primitive of the current trial's state (the table,
    the leg, the car, clutter ...). Otherwise, after ``move_delay_s``, the new frame is rendered and
    published (stamped now), then the answer goes out: ``plan.poses`` = one PoseStamped, the pose the
    camera is at (quaternion normalised). So every image stamped after the answer arrives is the new
    pose's. Before the first trial a valid request just moves the camera (nothing is rendered yet).

Publishes
    ``camera_topic``: the current frame at ``rate_hz``, once a trial has run (nothing before),
    stamped with the time it is published, strictly increasing; ``frame_id`` = the standard view's
    name when the camera is at a standard view's nominal pose (within 1 mm and 0.01 rad), else
    ``camera``.
    ``trigger_topic`` (``std_msgs/msg/Header``): per trial, ``frame_id`` = trial id, stamp = now, sent
    after the trial's first frame is in place (so every image stamped at or after it shows the trial).
    ``outcome_topic`` (``std_msgs/msg/String``): the trial's true outcome, right after the trigger.
    ``truth_topic`` (``diagnostic_msgs/msg/DiagnosticStatus``): name ``viewsel_sim/<trial id>``,
    level OK = success, ERROR = another class, message = the outcome, values = the true state
    (``trial index scene seed label physics_ms`` and the scene's state: insertion ``offset_mm
    tilt0_deg depth_mm tilt_deg leg_gap_mm occluded ...``, two-sided ``side touching
    hand_to_handle_mm occluded ...``; lists and mappings as compact JSON).
    ``standard_views`` (``geometry_msgs/msg/PoseArray``, latched, frame ``world``): the nominal poses
    of the scene's standard views (names, rings and positions are in the start-up log).

Threads
    Physics and rendering hold the scene's lock (:attr:`MujocoScene.lock`; the EGL context is
    released after every render), so any executor works. Callbacks are short (a trial ~15 ms plus a
    render; a pose request one render) and never block waiting for another node; the motion delay is
    an ``await`` on a timer, so the rig and the verifier may share one ``SingleThreadedExecutor``.
    Requests are served one at a time, in order.

A live run with the verifier::

    viewsel node sim_rig --ros-args -p scene:=insertion
    viewsel node verifier --ros-args -p model_dir:=model/ -p camera_topic:=camera/image
    ros2 service call /run_trial std_srvs/srv/Trigger   # message: trial=sim_0000 truth=success index=0
    ros2 topic echo /verdict                            # the verifier's verdict on sim_0000
"""

from __future__ import annotations

import json
import math
import sys
import threading
import time
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseArray, PoseStamped
from nav_msgs.srv import GetPlan
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile
from sensor_msgs.msg import CompressedImage, Image
from std_msgs.msg import Header, String
from std_srvs.srv import Trigger

from viewsel_ros.contract import Pose
from viewsel_ros.errors import ViewselError
from viewsel_ros.nodes.ros import pose_distance
from viewsel_ros.nodes.ros import (TrialTimers, declare_image_output, set_up_or_destroy, EVENT_QOS, LATCHED_QOS, RELIABILITY, a_string, boolean, declare, integer_in, non_negative,
                  now_ns, one_of, pose_stamped, pose_to_msg, positive, rgb_to_compressed, rgb_to_image, run_node,
                  sleep, to_stamp, validate_on_set)

NODE_NAME = "viewsel_sim_rig"
#: The scenes' frame (every pose of a scene is in it).
FRAME = "world"
SCENES = ("insertion", "two_sided")
#: A quaternion counts as unit when its norm is within this of 1.
QUATERNION_TOLERANCE = 1e-3
#: The automatic workspace radius is this times the farthest standard view's distance from the origin.
WORKSPACE_FACTOR = 1.25
#: A camera pose within this of a standard view's nominal pose gets the view's name as frame_id.
VIEW_MATCH = (1e-3, 1e-2)  # m, rad


def _non_empty(v: Any) -> str:
    return "" if isinstance(v, str) and v.strip() else "must be a non-empty string"


def goal_problem(goal: PoseStamped) -> tuple[Pose | None, str]:
    """The pose a GetPlan goal asks for (quaternion normalised), or None and why it cannot be used.

    Checks what does not need the scene: the frame (empty or ``world``), finite values, a unit
    quaternion (norm 1 ± :data:`QUATERNION_TOLERANCE`).
    """
    frame = goal.header.frame_id
    if frame not in ("", FRAME):
        return None, f"goal in frame {frame!r}: the sim rig's frame is {FRAME!r}"
    p, q = goal.pose.position, goal.pose.orientation
    pos = (float(p.x), float(p.y), float(p.z))
    quat = (float(q.x), float(q.y), float(q.z), float(q.w))
    if not all(math.isfinite(v) for v in (*pos, *quat)):
        return None, f"goal has a non-finite value (position {pos}, orientation {quat})"
    norm = math.sqrt(sum(v * v for v in quat))
    if abs(norm - 1.0) > QUATERNION_TOLERANCE:
        return None, f"goal orientation is not a unit quaternion (norm {norm:.6g})"
    return Pose(pos, tuple(v / norm for v in quat)), ""  # type: ignore[arg-type]


def inside_geoms(scene: Any, point: Any, margin: float = 0.0) -> list[str]:
    """Names of the rendered geoms (groups 0-2, primitives) of ``scene``'s current state that contain
    ``point`` or are closer to it than ``margin`` (m).

    Planes count as half-spaces (within their size, if finite); meshes and height fields are not
    checked (the scenes have none). Reads the geoms' placement of the last physics step; the caller
    holds ``scene.lock``.
    """
    import mujoco

    m, d = scene.model, scene.data
    g = mujoco.mjtGeom
    x = np.asarray(point, float)
    out: list[str] = []
    for i in range(m.ngeom):
        if m.geom_group[i] > 2 or m.geom_rgba[i][3] <= 0:
            continue
        local = d.geom_xmat[i].reshape(3, 3).T @ (x - d.geom_xpos[i])
        s = m.geom_size[i] + margin
        t = int(m.geom_type[i])
        if t == g.mjGEOM_PLANE:
            within = all(m.geom_size[i][k] <= 0 or abs(local[k]) <= m.geom_size[i][k] for k in (0, 1))
            hit = within and local[2] < margin
        elif t == g.mjGEOM_SPHERE:
            hit = float(np.linalg.norm(local)) < s[0]
        elif t == g.mjGEOM_CAPSULE:
            axis = min(max(local[2], -m.geom_size[i][1]), m.geom_size[i][1])
            hit = math.dist(local, (0.0, 0.0, axis)) < s[0]
        elif t == g.mjGEOM_ELLIPSOID:
            hit = float(np.sum((local / s) ** 2)) < 1.0
        elif t == g.mjGEOM_CYLINDER:
            hit = math.hypot(local[0], local[1]) < s[0] and abs(local[2]) < s[1]
        elif t == g.mjGEOM_BOX:
            hit = bool(np.all(np.abs(local) < s))
        else:
            continue
        if hit:
            out.append(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, i) or f"geom {i}")
    return out


def truth_values(state: Any) -> dict[str, str]:
    """A trial state's ``to_dict()`` as DiagnosticStatus values: scalars as text, the rest as compact JSON."""
    out: dict[str, str] = {}
    for key, value in state.to_dict().items():
        if isinstance(value, bool):
            out[key] = "true" if value else "false"
        elif isinstance(value, (str, int, float)):
            out[key] = str(value)
        elif isinstance(value, list) and all(isinstance(v, str) for v in value):
            out[key] = ",".join(value)
        else:
            out[key] = json.dumps(value, separators=(",", ":"))
    return out


class SimRigNode(Node):
    """A live simulated rig (MuJoCo): fresh physics trials, a camera that goes to any requested pose.

    See the module docstring for parameters, topics and services.

    Args:
        node_name: the node name (default ``viewsel_sim_rig``).
        **kwargs: passed to :class:`rclpy.node.Node` (``context``, ``parameter_overrides``, ...).

    Raises:
        ValueError: a parameter is invalid (the message names it and the reason).
        ViewselError: the scene cannot be built (MuJoCo missing, no offscreen OpenGL).
    """

    def __init__(self, node_name: str = NODE_NAME, **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self.scene: Any = None
        self._labels: list[str] = []  # true outcomes of the trials run so far (for ``balance``)
        set_up_or_destroy(self, self._setup)

    # ------------------------------------------------------------------ setup
    def _setup(self) -> None:
        self._declare_parameters()
        from viewsel_ros.sim.scenes import make_scene

        options = {"fine_classes": True} if self._fine_classes else {}
        self.scene = scene = make_scene(self._scene_name, seed=self._seed, width=self._width, height=self._height,
                                        **options)
        import mujoco

        with scene.lock:
            mujoco.mj_forward(scene.model, scene.data)  # valid geom placements before the first trial
        self.views = list(scene.views)
        self.views_config = scene.views_config()
        self._farthest_view = max(math.dist(v.position, (0.0, 0.0, 0.0)) for v in self.views)
        home = next((v for v in self.views if v.generic), self.views[0])

        self._lock = threading.RLock()
        self._trial_lock = threading.Lock()
        self._pose: Pose = home.pose
        self._msg: Image | CompressedImage | None = None
        self._last_stamp = 0
        self.trial_id: str | None = None
        self.truth: str | None = None
        self.state: Any = None
        self.trials_run = 0
        self.renders = 0
        self.render_ms = 0.0
        self.published = 0
        self.pose_requests = 0
        self.unreachable = 0
        # the first render creates the GL context (~0.3 s): pay it now, not in the first request
        t = time.perf_counter()
        scene.render(home.pose, noise=False)
        warm_ms = 1000 * (time.perf_counter() - t)

        self._publish_group = MutuallyExclusiveCallbackGroup()
        self._pose_group = MutuallyExclusiveCallbackGroup()
        self._trial_group = MutuallyExclusiveCallbackGroup()
        self._timer_group = ReentrantCallbackGroup()
        msg_type = CompressedImage if self._image_type == "compressed" else Image
        qos = QoSProfile(depth=self._camera_depth, history=HistoryPolicy.KEEP_LAST,
                         reliability=RELIABILITY[self._camera_reliability])
        self._pub_image = self.create_publisher(msg_type, self._camera_topic, qos)
        self._pub_trigger = self.create_publisher(Header, self._trigger_topic, EVENT_QOS)
        self._pub_outcome = self.create_publisher(String, self._outcome_topic, EVENT_QOS)
        self._pub_truth = self.create_publisher(DiagnosticStatus, self._truth_topic, EVENT_QOS)
        self._pub_views = self.create_publisher(PoseArray, "standard_views", LATCHED_QOS)
        if self._start_topic:
            start = self.resolve_topic_name(self._start_topic)
            if start == self.resolve_topic_name(self._trigger_topic):
                raise ValueError(f"parameter 'start_topic' = {self._start_topic!r} resolves to the trigger topic "
                                 f"{start}: the rig publishes its own trigger there after each trial, so it would "
                                 "start a trial on its own trigger, forever; use another topic (e.g. task_start)")
            self.create_subscription(Header, self._start_topic, self._on_start, EVENT_QOS,
                                     callback_group=self._trial_group)
        self.create_service(GetPlan, self._pose_service, self._on_get_plan, callback_group=self._pose_group)
        self.create_service(Trigger, "run_trial", self._on_run_trial, callback_group=self._trial_group)
        self.create_service(Trigger, "next_trial", self._on_run_trial, callback_group=self._trial_group)
        self._publish_timer = self.create_timer(1.0 / float(self._param("rate_hz")), self._publish_image,
                                                callback_group=self._publish_group)
        self._autoplay_timer = self.create_timer(float(self._param("period_s")), self._on_autoplay,
                                                 callback_group=self._trial_group,
                                                 autostart=bool(self._param("autoplay")))
        self._trial_timers = TrialTimers(self, self._publish_timer, self._autoplay_timer)
        self._pub_views.publish(PoseArray(header=Header(stamp=to_stamp(now_ns(self)), frame_id=FRAME),
                                          poses=[pose_to_msg(v.pose) for v in self.views]))
        log = self.get_logger()
        log.info(f"sim rig ready: scene {scene.key} (seed {self._seed}, classes {list(scene.classes)}, "
                 f"{self._width}x{self._height}, first render {warm_ms:.0f} ms); camera "
                 f"{self.resolve_topic_name(self._camera_topic)} at {self._param('rate_hz'):g} Hz, pose service "
                 f"{self.resolve_service_name(self._pose_service)} (any pose in frame {FRAME} within "
                 f"{self.workspace_radius:.2f} m of the origin), trigger {self.resolve_topic_name(self._trigger_topic)}"
                 f", outcome {self.resolve_topic_name(self._outcome_topic)}; call run_trial to start a trial")
        log.info(f"standard views (frame {FRAME}; nominal poses on {self.resolve_topic_name('standard_views')}): "
                 + "; ".join(self._ring_summary()))

    def _declare_parameters(self) -> None:
        ro = dict(read_only=True)
        num = dict(dynamic_typing=True)  # -p rate_hz:=100 (an integer) is fine too
        self._scene_name = declare(self, "scene", "insertion", "MuJoCo scene: insertion | two_sided",
                                   check=one_of(*SCENES), **ro)
        self._seed = declare(self, "seed", 1, "seed of the trial sequence (the generator's default is 0)",
                             check=integer_in(0, 2**32 - 1), **ro)
        declare(self, "balance", True, "aim each trial at the class that is behind so far (the label still "
                "comes from the physics), as the generator does", check=boolean)
        self._fine_classes = declare(self, "fine_classes", False, "insertion: outcomes rim/tilted/failure/success",
                                     check=boolean, **ro)
        if self._fine_classes and self._scene_name != "insertion":
            raise ValueError(f"parameter 'fine_classes' = True: only the insertion scene has finer classes, "
                             f"not {self._scene_name!r}")
        self._width = declare(self, "width", 320, "image width (px)", check=integer_in(1, 1280), **ro)
        self._height = declare(self, "height", 240, "image height (px)", check=integer_in(1, 960), **ro)
        self._noise = declare(self, "noise", True, "add the trial's pixel noise to each rendered frame",
                              check=boolean, **ro)
        self._camera_topic = declare(self, "camera_topic", "camera/image", "the moving camera's image topic",
                                     check=_non_empty, **ro).strip()
        self._image_type, self._encoding = declare_image_output(self, **ro)
        self._camera_reliability = declare(self, "camera_reliability", "reliable", "image QoS: reliable | best_effort",
                                           check=one_of("reliable", "best_effort"), **ro)
        self._camera_depth = declare(self, "camera_depth", 5, "image QoS depth", check=integer_in(1, 1000), **ro)
        self._pose_service = declare(self, "pose_service", "request_pose", "GetPlan service that moves the camera",
                                     check=_non_empty, **ro).strip()
        self._trigger_topic = declare(self, "trigger_topic", "task_done", "trigger published after each trial",
                                      check=_non_empty, **ro).strip()
        self._outcome_topic = declare(self, "outcome_topic", "outcome", "true outcome of each trial",
                                      check=_non_empty, **ro).strip()
        self._truth_topic = declare(self, "truth_topic", "truth", "true state of each trial (DiagnosticStatus)",
                                    check=_non_empty, **ro).strip()
        self._trial_prefix = declare(self, "trial_prefix", "sim", "trial ids are <prefix>_<index:04d>",
                                     check=_non_empty, **ro).strip()
        self._start_topic = declare(self, "start_topic", "", "Header topic that starts a trial; empty = off",
                                    check=a_string, **ro).strip()
        checks = {"rate_hz": positive, "move_delay_s": non_negative, "workspace_radius_m": non_negative,
                  "min_clearance_m": non_negative, "autoplay": boolean, "period_s": positive}
        declare(self, "rate_hz", 10.0, "image publishing rate (Hz)", check=positive, **num)
        declare(self, "move_delay_s", 0.0, "simulated camera motion time (s)", check=non_negative, **num)
        declare(self, "workspace_radius_m", 0.0, "reachable distance from the world origin (m); 0 = 1.25 x the "
                "farthest standard view's", check=non_negative, **num)
        declare(self, "min_clearance_m", 0.01, "closest a camera may be to a surface (m)", check=non_negative, **num)
        declare(self, "autoplay", False, "run a trial every period_s", check=boolean)
        declare(self, "period_s", 2.0, "autoplay period (s)", check=positive, **num)
        validate_on_set(self, checks)

    def _param(self, name: str) -> Any:
        return self.get_parameter(name).value


    def _ring_summary(self) -> list[str]:
        rings: dict[str, list[Any]] = {}
        for v in self.views:
            rings.setdefault(v.ring, []).append(v)
        out = []
        for ring, views in rings.items():
            v0 = views[0]
            names = views[0].name if len(views) == 1 else f"{views[0].name}..{views[-1].name}"
            out.append(f"{ring} {names} ({len(views)} at {v0.distance:g} m, {v0.elevation_deg:g} deg up, around "
                       f"({', '.join(f'{c:g}' for c in v0.poi)}))")
        return out

    @property
    def workspace_radius(self) -> float:
        """The reachable distance from the world origin (m): the parameter, or the automatic one."""
        r = float(self._param("workspace_radius_m"))
        return r if r > 0 else WORKSPACE_FACTOR * self._farthest_view

    @property
    def camera_pose(self) -> Pose:
        """Where the camera is."""
        with self._lock:
            return self._pose

    # ------------------------------------------------------------------ trials
    def run_trial(self, trial_id: str = "") -> tuple[bool, str]:
        """Run a fresh trial now (what ``run_trial``/``next_trial``, ``start_topic`` and autoplay call).

        Args:
            trial_id: the trial's id; empty = ``<trial_prefix>_<index:04d>``.

        Returns:
            (ran, message): ``message`` is ``trial=<id> truth=<class> index=<n>`` or the reason.
        """
        with self._trial_lock:
            index = self.trials_run
            tid = trial_id.strip() or f"{self._trial_prefix}_{index:04d}"
            scene = self.scene
            try:
                from viewsel_ros.sim.generate import balancing_intent

                intent = balancing_intent(self._labels) if self.get_parameter("balance").value else None
                with scene.lock:
                    state = scene.run_trial(index, intent=intent)
                    self._render(self.camera_pose)
            except ViewselError as exc:
                self.get_logger().error(f"trial {tid}: {exc}")
                return False, f"trial {tid} failed: {exc}"
            self.trials_run += 1
            self._labels.append(state.label)
            with self._lock:
                self.trial_id, self.truth, self.state = tid, state.label, state
            t = now_ns(self)
            self._pub_trigger.publish(Header(stamp=to_stamp(t), frame_id=tid))
            self._pub_outcome.publish(String(data=str(state.label)))
            self._pub_truth.publish(self._truth_status(tid, index, state))
            self._publish_image(min_ns=t + 1)
        self.get_logger().info(f"trial {tid}: {state.label}" + (
            f" ({state.fine_label})" if getattr(state, "fine_label", state.label) != state.label else "")
            + f", physics {1000 * state.physics_s:.0f} ms, render {self.render_ms:.0f} ms"
            + (f", clutter hides the detail from {','.join(state.occluded)}" if state.occluded else ""))
        return True, f"trial={tid} truth={state.label} index={index}"

    def _truth_status(self, tid: str, index: int, state: Any) -> DiagnosticStatus:
        values = {"trial": tid, "index": str(index), "scene": self.scene.key, "seed": str(self._seed),
                  **truth_values(state), "physics_ms": f"{1000 * state.physics_s:.1f}"}
        level = DiagnosticStatus.OK if state.label == "success" else DiagnosticStatus.ERROR
        return DiagnosticStatus(level=level, name=f"viewsel_sim/{tid}", message=str(state.label),
                                hardware_id=self.get_fully_qualified_name(),
                                values=[KeyValue(key=k, value=v) for k, v in values.items()])

    def _on_run_trial(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        response.success, response.message = self.run_trial()
        if self._param("autoplay") and response.success:
            self._autoplay_timer.reset()
        return response

    def _on_start(self, msg: Header) -> None:
        self.run_trial(msg.frame_id)

    def _on_autoplay(self) -> None:
        ok, message = self.run_trial()
        if not ok:
            self.get_logger().warning(f"autoplay: {message}")

    # ------------------------------------------------------------------ camera
    def _render(self, pose: Pose) -> None:
        """Render ``pose`` in the current trial and make it the published frame (scene lock held)."""
        t = time.perf_counter()
        rgb = self.scene.render(pose, noise=bool(self._noise))
        frame_id = self.view_at(pose) or "camera"
        if self._image_type == "compressed":
            msg: Image | CompressedImage = rgb_to_compressed(rgb, 0, frame_id, self._encoding)
        else:
            msg = rgb_to_image(rgb, 0, frame_id, self._encoding)
        with self._lock:
            self._pose, self._msg = pose, msg
            self.renders += 1
            self.render_ms = 1000 * (time.perf_counter() - t)

    def view_at(self, pose: Pose) -> str:
        """The standard view whose nominal pose ``pose`` is (within :data:`VIEW_MATCH`), or ``""``."""
        for v in self.views:
            d, ang = pose_distance(pose, v.pose)
            if d <= VIEW_MATCH[0] and ang <= VIEW_MATCH[1]:
                return v.name
        return ""

    def pose_problem(self, pose: Pose) -> str:
        """Why the camera cannot go to ``pose`` in the current state (workspace, geometry), or ``""``."""
        dist = math.dist(pose.position, (0.0, 0.0, 0.0))
        radius = self.workspace_radius
        if dist > radius:
            return f"position {dist:.3f} m from the origin is outside the workspace (radius {radius:.3f} m)"
        clearance = float(self._param("min_clearance_m"))
        with self.scene.lock:
            hits = inside_geoms(self.scene, pose.position, clearance)
        if hits:
            return (f"the camera would be inside or within {clearance:g} m of {', '.join(sorted(set(hits)))}")
        return ""

    async def _on_get_plan(self, request: GetPlan.Request, response: GetPlan.Response) -> GetPlan.Response:
        self.pose_requests += 1
        response.plan.header.frame_id = FRAME
        pose, reason = goal_problem(request.goal)
        if pose is not None:
            reason = self.pose_problem(pose)
        if reason:
            self.unreachable += 1
            self.get_logger().warning(f"pose request unreachable: {reason}")
            response.plan.header.stamp = to_stamp(now_ns(self))
            return response
        assert pose is not None
        d, ang = pose_distance(pose, self.camera_pose)
        moved = d > 1e-6 or ang > 1e-6  # (acos near 1 is ~1e-8 off for equal poses)
        if moved:
            await sleep(self, float(self._param("move_delay_s")), self._timer_group)
        with self.scene.lock:
            if self.scene.trial_index is None:  # no trial yet: nothing to render, the camera is there
                with self._lock:
                    self._pose = pose
            elif moved or self._msg is None:
                self._render(pose)
        t = now_ns(self)
        self._publish_image(min_ns=t)  # the new frame is on the topic before the answer goes out
        t = now_ns(self)
        response.plan.header.stamp = to_stamp(t)
        response.plan.poses = [pose_stamped(pose, FRAME, t)]
        return response

    def _publish_image(self, min_ns: int = 0) -> None:
        with self._lock:
            msg = self._msg
            if msg is None:
                return
            stamp = max(now_ns(self), min_ns, self._last_stamp + 1)
            self._last_stamp = stamp
            msg.header.stamp = to_stamp(stamp)
            self._pub_image.publish(msg)
            self.published += 1

    # ------------------------------------------------------------------ lifecycle
    def destroy_node(self) -> None:
        super().destroy_node()
        scene, self.scene = self.scene, None
        if scene is not None:
            scene.close()


def main(args: list[str] | None = None) -> int:
    """``ros2 run viewsel_ros sim_rig`` / ``viewsel node sim_rig``."""
    return run_node(SimRigNode, args)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
