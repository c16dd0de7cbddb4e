"""Tests of viewsel_ros.io.bags: real bags written and read with rosbags (MCAP and sqlite3)."""

from __future__ import annotations

import json
import logging
import shutil
from pathlib import Path

import numpy as np
import pytest
from bagfactory import (
    H,
    INTEROP,
    W,
    header,
    interop_bags,
    raw_image,
    string,
    trial_images,
    views_config,
    write_bag,
)

from viewsel_ros.io.bags import (
    WRITE_STEP_NS,
    ContractWriter,
    TrialReader,
    count_messages,
    inspect_bags,
    open_bag,
    read_trials,
)
from viewsel_ros.contract import ViewsConfig
from viewsel_ros.errors import BagError, ConfigError, ContractError, ImageError
from viewsel_ros.io.images import RAW_ENCODINGS, encode_image

CFG = views_config(2)
V0, V1 = CFG.views
TRIG, OUTC = CFG.trigger_topic, CFG.outcome_topic
IMG = "sensor_msgs/msg/Image"
MS = WRITE_STEP_NS
T0 = 10**18


def _grey(rgb: np.ndarray) -> np.ndarray:
    import cv2

    return np.repeat(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)[:, :, None], 3, axis=2)


def _img_msg(rgb: np.ndarray, t: int = 0) -> object:
    return raw_image(encode_image(rgb, "rgb8"), t)


def _flat(v: int, h: int = H, w: int = W) -> np.ndarray:
    return np.full((h, w, 3), v, np.uint8)


# ===================================================================================== round trip
@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
@pytest.mark.parametrize("fmt", [*sorted(RAW_ENCODINGS), "jpeg", "png"])
def test_round_trip_every_format(tmp_path: Path, storage: str, fmt: str) -> None:
    trials = [("a-1", "success"), ("a-2", "fail"), ("", "success")]
    written = write_bag(tmp_path / "bag", CFG, trials, storage=storage, image_format=fmt, seed=3)
    reader = TrialReader(tmp_path / "bag", CFG)
    got = list(reader)
    assert [t.trial_id for t in got] == ["a-1", "a-2", "bag/trial_0002"]
    assert [t.label for t in got] == ["success", "fail", "success"]
    assert [t.index for t in got] == [0, 1, 2]
    assert reader.dropped == [] and reader.warnings == []
    assert reader.stats["trials"] == 3 and reader.stats["triggers"] == 3 and reader.expected_trials == 3
    for t, imgs in zip(got, written.values()):
        assert t.source == str(tmp_path / "bag")
        assert list(t.images) == CFG.names
        for name, img in t.images.items():
            assert img.shape == (H, W, 3) and img.dtype == np.uint8 and img.flags.c_contiguous
            assert img.flags.writeable and img.base is None  # owns its memory
            if fmt == "jpeg":  # lossy on random noise: check it is this image, not another one
                other = written["a-1" if t.trial_id != "a-1" else "a-2"][name]
                assert np.corrcoef(img.ravel(), imgs[name].ravel())[0, 1] > 0.5
                assert abs(np.corrcoef(img.ravel(), other.ravel())[0, 1]) < 0.2
            elif fmt.startswith("mono"):
                np.testing.assert_array_equal(img, _grey(imgs[name]))
            else:
                np.testing.assert_array_equal(img, imgs[name])


@pytest.mark.parametrize("compression", ["message", "file", "storage"])
def test_compressed_bags_read_as_directory_and_bare_file(tmp_path: Path, compression: str) -> None:
    written = write_bag(tmp_path / "z", CFG, [("t", "success")], compression=compression)
    got = read_trials(tmp_path / "z", CFG)
    np.testing.assert_array_equal(got[0].images["view_00"], written["t"]["view_00"])
    if compression == "message":  # a bare storage file cut out of a message-compressed bag
        got = read_trials(tmp_path / "z" / "z.mcap", CFG)
        np.testing.assert_array_equal(got[0].images["view_01"], written["t"]["view_01"])


def test_bare_mcap_and_db3_files(tmp_path: Path) -> None:
    write_bag(tmp_path / "m", CFG, [("x", "success")])
    write_bag(tmp_path / "s", CFG, [("y", "fail")], storage="sqlite3")
    with open_bag(tmp_path / "s" / "s.db3") as bag:
        assert bag.storage == "sqlite3" and bag.name == "s" and bag.topics[TRIG].count == 1
    got = read_trials([tmp_path / "m" / "m.mcap", tmp_path / "s" / "s.db3", ], CFG)
    assert [(t.trial_id, t.label) for t in got] == [("x", "success"), ("y", "fail")]
    # metadata.yaml given instead of the directory
    assert read_trials(tmp_path / "m" / "metadata.yaml", CFG)[0].trial_id == "x"


def test_decode_false_yields_messages(tmp_path: Path) -> None:
    write_bag(tmp_path / "b", CFG, [("t", "success")], image_format="png")
    (trial,) = TrialReader(tmp_path / "b", CFG, decode=False)
    msg = trial.images["view_00"]
    assert msg.format == "rgb8; png compressed bgr8" and msg.header.frame_id == CFG.frame_id


def test_config_none_makes_every_image_topic_a_view(tmp_path: Path) -> None:
    write_bag(tmp_path / "b", CFG, [("t", "success")])
    reader = TrialReader(tmp_path / "b")
    assert reader.config.topics == CFG.topics
    assert reader.config.names == ["viewsel_view_00_image", "viewsel_view_01_image"]
    (trial,) = reader
    assert sorted(trial.images) == reader.config.names


def test_written_bag_reads_with_the_plain_mcap_decoder(tmp_path: Path) -> None:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    write_bag(tmp_path / "b", CFG, [("t-1", "success")], image_format="jpeg")
    seen = []
    with open(tmp_path / "b" / "b.mcap", "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            seen.append((channel.topic, schema.name, message.log_time))
            if channel.topic == TRIG:
                assert decoded.frame_id == "t-1"
            elif channel.topic == OUTC:
                assert decoded.data == "success"
            else:
                assert decoded.format == "rgb8; jpeg compressed bgr8" and decoded.header.frame_id == "world"
    assert [s[:2] for s in seen] == [(TRIG, "std_msgs/msg/Header"), (V0.topic, "sensor_msgs/msg/CompressedImage"),
                                     (V1.topic, "sensor_msgs/msg/CompressedImage"), (OUTC, "std_msgs/msg/String")]
    assert [s[2] - seen[0][2] for s in seen] == [0, MS, 2 * MS, 3 * MS]


# ===================================================================================== segmentation
def _odd_bag(tmp_path: Path, name: str = "odd") -> Path:
    """A bag written message by message: orphans, repeats, a missing view, a missing label."""
    path = tmp_path / name
    with ContractWriter(path, CFG) as w:
        t = T0
        w.write(V0.topic, IMG, _img_msg(_flat(99)), t)  # before the first trigger: ignored
        w.write(OUTC, "std_msgs/msg/String", string("fail"), t + 1)  # orphan outcome
        # trial "one": view_00 twice -> last wins
        w.write(TRIG, "std_msgs/msg/Header", header(t + 10, "one"), t + 10)
        w.write(V0.topic, IMG, _img_msg(_flat(1)), t + 11)
        w.write(V1.topic, IMG, _img_msg(_flat(2)), t + 12)
        w.write(V0.topic, IMG, _img_msg(_flat(3)), t + 13)
        w.write(OUTC, "std_msgs/msg/String", string("success"), t + 14)
        # trial "two": view_01 missing
        w.write(TRIG, "std_msgs/msg/Header", header(t + 20, "two"), t + 20)
        w.write(V0.topic, IMG, _img_msg(_flat(4)), t + 21)
        w.write(OUTC, "std_msgs/msg/String", string("fail"), t + 22)
        # trial "three": no outcome
        w.write(TRIG, "std_msgs/msg/Header", header(t + 30, "three"), t + 30)
        w.write(V0.topic, IMG, _img_msg(_flat(5)), t + 31)
        w.write(V1.topic, IMG, _img_msg(_flat(6)), t + 32)
        # trial "four": complete, stamp 0 in the header -> log time
        w.write(TRIG, "std_msgs/msg/Header", header(0, "four"), t + 40)
        w.write(V1.topic, IMG, _img_msg(_flat(7)), t + 41)
        w.write(V0.topic, IMG, _img_msg(_flat(8)), t + 42)
        w.write(OUTC, "std_msgs/msg/String", string("fail"), t + 43)
    return path


def test_segmentation_rules(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    path = _odd_bag(tmp_path)
    reader = TrialReader(path, CFG)
    with caplog.at_level(logging.WARNING, logger="viewsel_ros.io.bags"):
        got = list(reader)
    assert [(t.trial_id, t.label) for t in got] == [("one", "success"), ("four", "fail")]
    one, four = got
    assert one.images["view_00"][0, 0, 0] == 3 and one.images["view_01"][0, 0, 0] == 2  # last image wins
    assert four.images["view_00"][0, 0, 0] == 8
    assert one.stamp_ns == T0 + 10 and four.stamp_ns == T0 + 40
    assert reader.dropped[0][0] == "two" and "missing view(s) ['view_01']" in reader.dropped[0][1]
    assert reader.dropped[1][0] == "three" and "no label" in reader.dropped[1][1]
    assert reader.stats["orphan_images"] == 1 and reader.stats["orphan_outcomes"] == 1
    assert reader.stats["dropped"] == 2 and reader.stats["trials"] == 2
    logged = [r.getMessage() for r in caplog.records if r.name == "viewsel_ros.io.bags"]
    assert logged == reader.warnings
    assert any("trial 'two' dropped: missing view(s) ['view_01']" in m for m in logged)
    assert any("trial 'three' dropped: no label" in m for m in logged)
    assert any("1 outcome message(s) before the first trigger" in m for m in logged)


def test_strict_raises_on_a_missing_view(tmp_path: Path) -> None:
    reader = TrialReader(_odd_bag(tmp_path), CFG, strict=True)
    it = iter(reader)
    assert next(it).trial_id == "one"
    with pytest.raises(ContractError, match=r"trial 'two': missing view\(s\) \['view_01'\]") as err:
        next(it)
    assert "fix:" in str(err.value)


def test_labels_csv_overrides_outcome_and_warns_on_unknown_ids(tmp_path: Path) -> None:
    path = _odd_bag(tmp_path)
    reader = TrialReader(path, CFG, labels={"one": "fail", "three": "success", "ghost": "fail"})
    got = list(reader)
    assert [(t.trial_id, t.label) for t in got] == [("one", "fail"), ("three", "success"), ("four", "fail")]
    assert [d[0] for d in reader.dropped] == ["two"]
    assert any("1 trial id(s) not found in the bags: ghost" in w for w in reader.warnings)


def test_trials_of_different_bags_never_merge(tmp_path: Path) -> None:
    with ContractWriter(tmp_path / "first", CFG) as w:
        w.write_trial("a", {"view_00": _flat(1), "view_01": _flat(2)}, "success")
        w.write_trial("b", {"view_00": _flat(3)}, "fail")  # view_01 missing at the end of the bag
    with ContractWriter(tmp_path / "second", CFG) as w:
        w.write(V1.topic, IMG, _img_msg(_flat(4)), T0)  # would complete "b" if bags merged
        w.write_trial("c", {"view_00": _flat(5), "view_01": _flat(6)}, "fail", stamp_ns=T0 + MS)
    reader = TrialReader([tmp_path / "first", tmp_path / "second"], CFG)
    assert [t.trial_id for t in reader] == ["a", "c"]
    assert reader.dropped[0][0] == "b" and reader.stats["bags"] == 2 and reader.stats["orphan_images"] == 1


def test_generated_ids_are_unique_per_bag(tmp_path: Path) -> None:
    write_bag(tmp_path / "x" / "rec", CFG, [("", "success"), ("", "fail")])
    write_bag(tmp_path / "y" / "rec", CFG, [("", "success")])
    write_bag(tmp_path / "other", CFG, [("", "fail")])
    ids = [t.trial_id for t in TrialReader([tmp_path / "x" / "rec", tmp_path / "y" / "rec",
                                            tmp_path / "other"], CFG)]
    assert ids == ["x/rec/trial_0000", "x/rec/trial_0001", "y/rec/trial_0000", "other/trial_0000"]


def test_duplicate_trial_ids_across_bags(tmp_path: Path) -> None:
    write_bag(tmp_path / "a", CFG, [("t1", "success")])
    write_bag(tmp_path / "b", CFG, [("t1", "fail")])
    with pytest.raises(ContractError, match=r"trial id 't1' occurs twice \(also in .*a\).*unique frame_id"):
        list(TrialReader([tmp_path / "a", tmp_path / "b"], CFG))
    write_bag(tmp_path / "c", CFG, [("t2", "success"), ("t2", "fail")])
    with pytest.raises(ContractError, match=r"occurs twice \(in this bag\)"):
        list(TrialReader(tmp_path / "c", CFG))


def test_images_of_different_sizes_are_resized_to_the_first(tmp_path: Path) -> None:
    with ContractWriter(tmp_path / "b", CFG) as w:
        w.write_trial("small", {"view_00": _flat(10), "view_01": _flat(20)}, "success")
        w.write_trial("big", {"view_00": _flat(30, 2 * H, 2 * W), "view_01": _flat(40)}, "fail")
        w.write_trial("big2", {"view_00": _flat(50, 2 * H, 2 * W), "view_01": _flat(60)}, "fail")
    reader = TrialReader(tmp_path / "b", CFG)
    got = list(reader)
    assert [t.images["view_00"].shape for t in got] == [(H, W, 3)] * 3
    assert got[1].images["view_00"][0, 0, 0] == 30
    assert reader.stats["resized"] == 2
    assert len([w for w in reader.warnings if "resized" in w]) == 1  # once per view and size
    assert "image 64x48 differs from the view's first image 32x24" in reader.warnings[0]


def test_undecodable_image_drops_the_trial(tmp_path: Path) -> None:
    with ContractWriter(tmp_path / "b", CFG) as w:
        t = w.write_trial("good", trial_images(CFG, 1), "success")
        w.write(TRIG, "std_msgs/msg/Header", header(t, "bad-enc"), t)
        w.write(V0.topic, IMG, raw_image({"height": H, "width": W, "encoding": "yuv422", "is_bigendian": 0,
                                          "step": W * 2, "data": np.zeros(H * W * 2, np.uint8)}), t + 1)
        w.write(V1.topic, IMG, _img_msg(_flat(1)), t + 2)
        w.write(OUTC, "std_msgs/msg/String", string("fail"), t + 3)
        w.write(TRIG, "std_msgs/msg/Header", header(t + 10, "bad-cdr"), t + 10)
        w.write(V0.topic, IMG, b"\x00\x01\x00\x00garbage", t + 11)
        w.write(V1.topic, IMG, _img_msg(_flat(1)), t + 12)
        w.write(OUTC, "std_msgs/msg/String", string("fail"), t + 13)
    reader = TrialReader(tmp_path / "b", CFG)
    assert [t.trial_id for t in reader] == ["good"]
    (id1, why1), (id2, why2) = reader.dropped
    assert id1 == "bad-enc" and "view 'view_00': undecodable image: unsupported image encoding 'yuv422'" in why1
    assert id2 == "bad-cdr" and "corrupt sensor_msgs/msg/Image message" in why2
    with pytest.raises(ImageError, match=r"trial 'bad-enc', view 'view_00'.*'yuv422'"):
        list(TrialReader(tmp_path / "b", CFG, strict=True))


def test_legacy_type_names(tmp_path: Path) -> None:
    path = tmp_path / "legacy"
    with ContractWriter(path, CFG) as w:
        for i, label in enumerate(["success", "fail"]):
            t = T0 + i * 100
            w.write(TRIG, "std_msgs/Header", header(t, f"L{i}"), t)
            w.write(V0.topic, "sensor_msgs/Image", _img_msg(_flat(i)), t + 1)
            w.write(V1.topic, "sensor_msgs/Image", _img_msg(_flat(i + 5)), t + 2)
            w.write(OUTC, "std_msgs/String", string(label), t + 3)
    with open_bag(path) as bag:
        assert bag.topics[V0.topic].stored_type == "sensor_msgs/Image"
        assert bag.topics[V0.topic].msgtype == IMG and bag.image_topics == [V0.topic, V1.topic]
    got = read_trials(path, CFG)
    assert [(t.trial_id, t.label, int(t.images["view_01"][0, 0, 0])) for t in got] == [
        ("L0", "success", 5), ("L1", "fail", 6)]
    report = inspect_bags(path, CFG)
    assert report.ok and "stored as sensor_msgs/Image" in report.to_text()


# ===================================================================================== bad input
def test_missing_path(tmp_path: Path) -> None:
    with pytest.raises(BagError, match=r"nope: bag not found \(fix: pass a rosbag2 directory"):
        open_bag(tmp_path / "nope")


def test_empty_directory(tmp_path: Path) -> None:
    (tmp_path / "empty").mkdir()
    with pytest.raises(BagError, match="empty directory, not a bag"):
        TrialReader(tmp_path / "empty", CFG)


def test_directory_without_metadata(tmp_path: Path) -> None:
    write_bag(tmp_path / "b", CFG, [("t", "success")])
    (tmp_path / "b" / "metadata.yaml").unlink()
    with pytest.raises(BagError, match=r"no metadata.yaml \(it holds \['b.mcap'\]\).*ros2 bag reindex"):
        open_bag(tmp_path / "b")
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "notes.txt").write_text("x")
    with pytest.raises(BagError, match="not a rosbag2 directory"):
        open_bag(tmp_path / "junk")


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_truncated_bag(tmp_path: Path, storage: str) -> None:
    write_bag(tmp_path / "b", CFG, [("t", "success"), ("u", "fail")], storage=storage)
    (f,) = [p for p in (tmp_path / "b").iterdir() if p.suffix in (".mcap", ".db3")]
    data = f.read_bytes()
    f.write_bytes(data[: len(data) // 2])
    for target in (tmp_path / "b", f):
        with pytest.raises(BagError, match=r"(cannot open|cannot read).*truncated or corrupt") as err:
            list(TrialReader(target, CFG))
        assert str(target) in str(err.value)


@pytest.mark.parametrize("suffix", [".mcap", ".db3"])
def test_garbage_file(tmp_path: Path, suffix: str) -> None:
    f = tmp_path / f"garbage{suffix}"
    f.write_bytes(b"this is not a bag at all" * 100)
    with pytest.raises(BagError, match=rf"garbage\{suffix}: cannot open the bag: .*truncated or corrupt"):
        open_bag(f)


def test_empty_and_unsupported_files(tmp_path: Path) -> None:
    (tmp_path / "e.mcap").write_bytes(b"")
    with pytest.raises(BagError, match="file is empty"):
        open_bag(tmp_path / "e.mcap")
    (tmp_path / "old.bag").write_bytes(b"#ROSBAG V2.0\n")
    with pytest.raises(BagError, match=r"unsupported file type '.bag' \(a ROS 1 bag: convert it with 'rosbags-convert'\)"):
        open_bag(tmp_path / "old.bag")


def test_unknown_storage_in_metadata(tmp_path: Path) -> None:
    write_bag(tmp_path / "b", CFG, [("t", "success")])
    meta = tmp_path / "b" / "metadata.yaml"
    meta.write_text(meta.read_text().replace("storage_identifier: mcap", "storage_identifier: rosbag_v3"))
    with pytest.raises(BagError, match=r"Storage plugin 'rosbag_v3' not supported.*ros2 bag convert"):
        open_bag(tmp_path / "b")


def test_no_image_topics(tmp_path: Path) -> None:
    with ContractWriter(tmp_path / "noimg", CFG) as w:
        w.write("/chatter", "std_msgs/msg/String", string("hi"), T0)
        w.write(TRIG, "std_msgs/msg/Header", header(T0, "t"), T0 + 1)
    with pytest.raises(ContractError, match=r"not a viewsel recording: no image topics "
                                            r"\(topics: /chatter, /viewsel/task_done\)"):
        TrialReader(tmp_path / "noimg")
    with pytest.raises(ContractError, match="no image topics"):
        TrialReader(tmp_path / "noimg", CFG)
    assert "no image topics" in inspect_bags(tmp_path / "noimg").bags[0].problems[0]


def test_view_topic_missing_from_the_bag(tmp_path: Path) -> None:
    write_bag(tmp_path / "b", CFG, [("t", "success")])
    cfg3 = views_config(3)
    with pytest.raises(ContractError) as err:
        TrialReader(tmp_path / "b", cfg3)
    text = str(err.value)
    assert str(tmp_path / "b") in text and "view 'view_02': topic /viewsel/view_02/image is not in the bag" in text
    assert "['/viewsel/view_00/image', '/viewsel/view_01/image']" in text


def test_view_topic_without_messages(tmp_path: Path) -> None:
    from rosbags.rosbag2 import Writer

    from viewsel_ros.io.bags import typestore

    ts = typestore()
    path = tmp_path / "silent"
    with Writer(path, version=9) as wr:  # a declared camera topic that never published
        for topic, mt in [(TRIG, "std_msgs/msg/Header"), (V0.topic, IMG), (V1.topic, IMG), (OUTC, "std_msgs/msg/String")]:
            conn = wr.add_connection(topic, mt, typestore=ts)
            if topic == TRIG:
                wr.write(conn, T0, ts.serialize_cdr(header(T0, "t"), mt))
            elif topic == V0.topic:
                wr.write(conn, T0 + 1, ts.serialize_cdr(_img_msg(_flat(1)), mt))
            elif topic == OUTC:
                wr.write(conn, T0 + 2, ts.serialize_cdr(string("fail"), mt))
    with pytest.raises(ContractError, match=r"view 'view_01': topic /viewsel/view_01/image has no messages"):
        TrialReader(path, CFG)
    problems = inspect_bags(path, CFG).bags[0].problems
    assert "view topic /viewsel/view_01/image has no messages" in problems


def test_no_trigger_and_no_outcome(tmp_path: Path) -> None:
    write_bag(tmp_path / "b", CFG, [("t", "success")])
    cfg = views_config(2, trigger_topic="/other/trigger")
    with pytest.raises(ContractError, match=r"no trigger topic /other/trigger.*record the trigger topic /other/trigger"):
        TrialReader(tmp_path / "b", cfg)
    cfg = views_config(2, outcome_topic="/other/outcome")
    with pytest.raises(ContractError, match=r"no outcome \(topic /other/outcome is missing\) and no labels CSV"):
        TrialReader(tmp_path / "b", cfg)
    # a labels CSV replaces the outcome topic
    assert [t.label for t in TrialReader(tmp_path / "b", cfg, labels={"t": "fail"})] == ["fail"]


def test_no_bags_given() -> None:
    with pytest.raises(BagError, match="no bag given"):
        TrialReader([], CFG)


# ===================================================================================== writer
def test_writer_leaves_nothing_on_failure(tmp_path: Path) -> None:
    target = tmp_path / "out" / "bag"
    with pytest.raises(RuntimeError, match="boom"):
        with ContractWriter(target, CFG) as w:
            w.write_trial("t", trial_images(CFG, 0), "success")
            raise RuntimeError("boom")
    assert not target.exists() and list((tmp_path / "out").iterdir()) == []
    with pytest.raises(ImageError):
        with ContractWriter(target, CFG) as w:
            w.write_trial("t", {"view_00": np.zeros((4, 4), np.uint8)}, "success")
    assert list((tmp_path / "out").iterdir()) == []


def test_writer_refuses_to_overwrite(tmp_path: Path) -> None:
    write_bag(tmp_path / "b", CFG, [("t", "success")])
    with pytest.raises(BagError, match=r"b: exists already; the writer never overwrites \(fix: choose a new"):
        ContractWriter(tmp_path / "b", CFG)


def test_writer_argument_errors(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="unknown bag storage 'rosbag1'"):
        ContractWriter(tmp_path / "b", CFG, storage="rosbag1")
    with pytest.raises(ConfigError, match="unknown image format 'tiff'"):
        ContractWriter(tmp_path / "b", CFG, image_format="tiff")
    with pytest.raises(ConfigError, match="unknown compression 'storage' for sqlite3"):
        ContractWriter(tmp_path / "b", CFG, storage="sqlite3", compression="storage")
    with ContractWriter(tmp_path / "b", CFG) as w:
        with pytest.raises(ContractError, match=r"unknown view\(s\) \['cam9'\]"):
            w.write_trial("t", {"cam9": _flat(0)}, "success")
        nxt = w.write_trial("t", trial_images(CFG, 0), "success", stamp_ns=T0)
        assert nxt == T0 + 4 * MS
        with pytest.raises(ContractError, match="is not after the last written message"):
            w.write_trial("u", trial_images(CFG, 0), "success", stamp_ns=T0)
    with pytest.raises(BagError, match="the writer is not open"):
        w.write(TRIG, "std_msgs/msg/Header", header(0), 0)


# ===================================================================================== inspection
def test_inspect_a_clean_bag(tmp_path: Path) -> None:
    write_bag(tmp_path / "b", CFG, [("t1", "success"), ("t2", "fail"), ("t3", "fail")], image_format="png")
    report = inspect_bags(tmp_path / "b", CFG)
    (bag,) = report.bags
    assert report.ok and bag.problems == [] and bag.storage == "mcap"
    assert bag.trigger_count == 3 and bag.trials == 3 and bag.complete_trials == 3
    assert bag.label_counts == {"success": 1, "fail": 2}
    topic = bag.topic(V0.topic)
    assert topic is not None and topic.count == 3 and topic.sizes == [(H, W)]
    assert topic.encodings == ["rgb8; png compressed bgr8"]
    data = json.loads(json.dumps(report.to_dict()))
    assert data["ok"] is True and data["problems"] == [] and data["bags"][0]["label_counts"] == {"success": 1, "fail": 2}
    assert data["bags"][0]["image_topics"] == CFG.topics
    assert [t["sizes"] for t in data["bags"][0]["topics"] if t["topic"] == V0.topic] == [[[H, W]]]
    assert count_messages(tmp_path / "b", TRIG) == 3 and count_messages(tmp_path / "b", "/nothing") == 0
    text = report.to_text()
    assert "32x24 rgb8; png compressed bgr8" in text and "no problems" in text and "3 complete trial(s)" in text


def test_inspect_lists_problems(tmp_path: Path) -> None:
    path = _odd_bag(tmp_path)
    with ContractWriter(tmp_path / "sizes", CFG) as w:
        w.write_trial("s1", trial_images(CFG, 0), "success")
        w.write_trial("s2", trial_images(CFG, 1, h=2 * H), "fail")
        w.write(V1.topic, IMG, raw_image({"height": H, "width": W, "encoding": "rgb8", "is_bigendian": 0,
                                          "step": W * 3, "data": np.zeros(10, np.uint8)}), w.write_trial("s3", {}, "fail"))
    report = inspect_bags([path, tmp_path / "sizes"], views_config(3))
    odd, sizes = report.bags
    problems = "\n".join(odd.problems)
    assert "view 'view_02': topic /viewsel/view_02/image is not in the bag" in problems
    assert "1 of 4 trial(s) miss a view (no image after the trigger): two (view_01)" in problems
    assert "1 of 4 trial(s) have no outcome message: three" in problems
    assert "1 outcome message(s) before the first trigger" in problems
    assert odd.complete_trials == 2 and odd.label_counts == {"success": 1, "fail": 2}
    problems = "\n".join(sizes.problems)
    assert "topic /viewsel/view_01/image has images of different sizes (32x24, 32x48)" in problems
    assert "topic /viewsel/view_01/image: 1 undecodable image(s): rgb8 image 32x24 with step 96 needs" in problems
    assert "s3 (view_00, view_01)" in problems  # an undecodable image does not count as the view's image
    assert not report.ok and all(p.startswith(str(tmp_path)) for p in report.problems)


def test_inspect_duplicate_ids_across_bags(tmp_path: Path) -> None:
    write_bag(tmp_path / "a", CFG, [("t1", "success")])
    write_bag(tmp_path / "b", CFG, [("t1", "fail")])
    report = inspect_bags([tmp_path / "a", tmp_path / "b"], CFG)
    assert report.bags[0].problems == []
    assert "duplicate trial id(s): t1" in report.bags[1].problems[0]


# ===================================================================================== interop
needs_interop = pytest.mark.skipif(not INTEROP.is_dir(), reason="../shared/interop is absent (fresh clone)")
#: The one interop bag that cannot be read: its topics are not CDR-serialised (rosbag2's own test data).
WRONG_RMW = INTEROP / "rosbag2" / "rosbag2_tests" / "resources" / "mcap" / "wrong_rmw_test"


@needs_interop
@pytest.mark.parametrize("bag", [b for b in interop_bags() if b != WRONG_RMW],
                         ids=lambda p: str(p.relative_to(INTEROP)))
def test_interop_bags_are_inspected(bag: Path) -> None:
    report = inspect_bags(bag)
    assert report.to_text().startswith(f"bag {bag}")
    with open_bag(bag) as b:  # every message is read (none hidden by QoS or compression quirks)
        assert sum(1 for _ in b.messages()) == b.message_count == sum(t.count for t in b.topics.values())
    # none follows the contract: training must refuse with a clear message
    with pytest.raises(ContractError, match="not a viewsel recording") as err:
        TrialReader(bag)
    assert str(bag) in str(err.value) and err.value.fix


@needs_interop
def test_interop_bag_of_another_serialization_format_is_refused_clearly() -> None:
    assert WRONG_RMW in interop_bags()
    for read in (open_bag, inspect_bags, TrialReader):
        with pytest.raises(BagError) as err:
            read(WRONG_RMW)
        assert (err.value.where, err.value.problem, err.value.fix) == (
            str(WRONG_RMW), "cannot open the bag: Serialization format {'wrong_format'} is not supported.",
            "only CDR-serialised bags (the ROS 2 default) can be read; record with the default rmw")


@needs_interop
def test_interop_soccer_goal_legacy_zstd_bag() -> None:
    for path in (INTEROP / "soccer_goal_only12", INTEROP / "soccer_goal_only12" / "soccer_goal_12.mcap"):
        (bag,) = inspect_bags(path).bags
        (topic,) = bag.topics
        assert (topic.topic, topic.msgtype, topic.stored_type) == ("/camera/image_raw", IMG, "sensor_msgs/Image")
        assert topic.count == 2 and topic.sizes == [(480, 640)] and topic.encodings == ["rgb8"]
        assert topic.undecodable == 0 and bag.image_topics == ["/camera/image_raw"]
        assert any("no trigger topic /viewsel/task_done" in p for p in bag.problems)
        with pytest.raises(ContractError, match=r"not a viewsel recording: no trigger topic /viewsel/task_done"
                                                r".*record the trigger topic /viewsel/task_done"):
            TrialReader(path)
        with pytest.raises(ContractError, match="no trigger topic"):
            TrialReader(path, ViewsConfig.from_dict({"views": [{"name": "cam", "topic": "/camera/image_raw"}]}),
                        labels={"x": "success"})
    # the images decode too
    with open_bag(INTEROP / "soccer_goal_only12") as b:
        from viewsel_ros.io.images import msg_to_rgb
        imgs = [msg_to_rgb(b.deserialize(raw, mt)) for _, mt, _, raw in b.messages()]
    assert [i.shape for i in imgs] == [(480, 640, 3)] * 2 and imgs[0].std() > 10


@needs_interop
def test_interop_qos_mismatch_does_not_hide_messages() -> None:
    # metadata.yaml QoS differs from the channel QoS; rosbags' directory reader yields 0 messages
    with open_bag(INTEROP / "rosbag2/rosbag2_py/test/resources/mcap/talker") as bag:
        counts: dict[str, int] = {}
        for topic, *_ in bag.messages():
            counts[topic] = counts.get(topic, 0) + 1
        assert counts == {t: i.count for t, i in bag.topics.items() if i.count}


@needs_interop
def test_interop_undecodable_images_are_reported() -> None:
    (bag,) = inspect_bags(INTEROP / "rosbags-rs" / "test_bag_mcap").bags
    raw = bag.topic("/test/sensor_msgs/image")
    assert raw is not None and raw.undecodable == 2 and "needs 921600 bytes, data has 30" in raw.first_error
    assert any("/test/sensor_msgs/compressed_image: 1 undecodable" in p for p in bag.problems)


def test_reading_writes_nothing_next_to_the_bag(tmp_path: Path) -> None:
    """Reading never writes next to the bag (the interop files are read-only)."""
    write_bag(tmp_path / "b", CFG, [("t", "success")], compression="file")
    before = sorted(p.name for p in (tmp_path / "b").iterdir())
    list(TrialReader(tmp_path / "b", CFG))
    inspect_bags(tmp_path / "b", CFG)
    assert sorted(p.name for p in (tmp_path / "b").iterdir()) == before
    shutil.rmtree(tmp_path / "b")
