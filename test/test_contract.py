"""The recording contract: views file validation, labels CSV, trial segmentation."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from viewsel_ros.contract import (TrialSegmenter, ViewsConfig, load_labels_csv, normalize_type,
                                  view_name_for_topic)
from viewsel_ros.errors import ConfigError, ViewselError

REPO = Path(__file__).resolve().parents[1]


def _write(tmp_path: Path, data) -> Path:
    p = tmp_path / "views.yaml"
    p.write_text(yaml.safe_dump(data) if not isinstance(data, str) else data)
    return p


def _views(*names, **extra):
    return {"views": [{"name": n, "topic": f"/cam/{n}/image", **extra} for n in names]}


def test_example_views_file_is_valid():
    cfg = ViewsConfig.load(REPO / "config" / "views.example.yaml")
    assert cfg.trigger_topic == "/viewsel/task_done" and cfg.outcome_topic == "/viewsel/outcome"
    assert cfg.success_class == "success"
    assert cfg.generic_views == ["overview"]
    assert cfg.view("view_01").roi == (80, 40, 160, 160)
    assert cfg.view("view_00").pose is not None and cfg.view("overview").pose is None


def test_round_trip(tmp_path):
    cfg = ViewsConfig.load(REPO / "config" / "views.example.yaml")
    cfg.save(tmp_path / "out.yaml")
    assert ViewsConfig.load(tmp_path / "out.yaml") == cfg


@pytest.mark.parametrize("data, needle", [
    ({"views": [{"name": "a", "topic": "/x"}, {"name": "a", "topic": "/y"}]}, "duplicate view name 'a'"),
    ({"views": [{"name": "a", "topic": "/x"}, {"name": "b", "topic": "/x"}]}, "duplicate view topic '/x'"),
    (_views("a", pose={"position": [0, 0, 0], "orientation": [0, 0, 0, 2]}), "has norm 2.0000, not 1"),
    (_views("a", pose={"position": [0, 0], "orientation": [0, 0, 0, 1]}), "position: must be a list of 3 numbers"),
    (_views("a", roi=[0, 0, -5, 10]), "is not [x, y, w, h]"),
    (_views("a", generic="yes"), "must be true or false"),
    ({"views": []}, "must be a non-empty list"),
    ({"views": [{"name": "9bad", "topic": "/x"}]}, "is not a valid view name"),
    ({"views": [{"name": "a"}]}, "has no topic"),
    ({"views": [{"name": "a", "topic": "no spaces"}]}, "is not a valid ROS topic name"),
    ({"views": [{"name": "a", "topic": "/x", "colour": 1}]}, "unknown key(s) ['colour']"),
    ({"camera": 1, "views": [{"name": "a", "topic": "/x"}]}, "unknown key(s) ['camera']"),
    ({"trigger_topic": "/x", "views": [{"name": "a", "topic": "/x"}]}, "used twice"),
    ([1, 2], "must be a mapping"),
])
def test_bad_views_files_name_file_and_problem(tmp_path, data, needle):
    path = _write(tmp_path, data)
    with pytest.raises(ConfigError) as err:
        ViewsConfig.load(path)
    assert needle in str(err.value)
    assert str(path) in str(err.value)


def test_missing_and_unparsable_views_file(tmp_path):
    with pytest.raises(ConfigError, match="views file not found"):
        ViewsConfig.load(tmp_path / "nope.yaml")
    with pytest.raises(ConfigError, match="not valid YAML"):
        ViewsConfig.load(_write(tmp_path, "views: [unclosed"))


def test_quaternion_is_normalised_within_tolerance(tmp_path):
    cfg = ViewsConfig.load(_write(tmp_path, _views("a", pose={"position": [1, 2, 3], "orientation": [0, 0, 0, 1.0005]})))
    assert cfg.views[0].pose.orientation[3] == pytest.approx(1.0)


def test_default_config_from_topics():
    cfg = ViewsConfig.for_topics(["/cam/b/image_raw", "/cam/a/image_raw", "/viewsel/task_done"])
    assert cfg.names == ["cam_a_image_raw", "cam_b_image_raw"]
    assert all(v.pose is None for v in cfg.views)
    assert view_name_for_topic("/1cam") == "v_1cam"


def test_normalize_type_accepts_legacy_names():
    assert normalize_type("sensor_msgs/Image") == "sensor_msgs/msg/Image"
    assert normalize_type("sensor_msgs/msg/CompressedImage") == "sensor_msgs/msg/CompressedImage"


def test_labels_csv(tmp_path):
    p = tmp_path / "labels.csv"
    p.write_text("trial,label\n# comment\nt1,success\n t2 , failure \n\n")
    assert load_labels_csv(p) == {"t1": "success", "t2": "failure"}
    p.write_text("t1,success\nt1,failure\n")
    with pytest.raises(ConfigError, match=r"labels.csv:2: trial 't1' is listed twice"):
        load_labels_csv(p)
    p.write_text("t1\n")
    with pytest.raises(ConfigError, match="expected 'trial,label'"):
        load_labels_csv(p)
    with pytest.raises(ConfigError, match="labels CSV not found"):
        load_labels_csv(tmp_path / "none.csv")


def test_segmenter_last_image_wins_and_orphans_are_counted():
    seg: TrialSegmenter[str] = TrialSegmenter("bag")
    seg.image("a", "orphan")
    seg.outcome("success")
    out = list(seg.trigger("t1", 10))
    assert out == []
    seg.image("a", "first")
    seg.image("a", "second")
    seg.image("b", "only")
    seg.outcome("failure")
    (t1,) = list(seg.trigger("", 20))
    assert t1.trial_id == "t1" and t1.images == {"a": "second", "b": "only"} and t1.label == "failure"
    seg.image("a", "x")
    (t2,) = list(seg.finish())
    assert t2.trial_id == "trial_0001" and t2.label is None and t2.missing_views(["a", "b"]) == ["b"]
    assert seg.orphan_images == 1 and seg.orphan_outcomes == 1
    assert list(seg.finish()) == []


def test_error_one_line_format():
    e = ViewselError("bag.mcap", "is truncated", "re-record it")
    assert str(e) == "bag.mcap: is truncated (fix: re-record it)"
