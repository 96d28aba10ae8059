"""Recordings (MCAP, ROS 2 messages): read back by independent readers, bit for bit.

Three readers that share nothing with coopctrl's writer check every recording: rosbags' own MCAP
reader and CDR deserializer, the ``mcap`` package's reader with ``mcap-ros2-support``'s decoder
(which parses the schemas the file carries), and :func:`coopctrl.load_run`.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

import coopctrl as cc
from coopctrl.scenarios.youbots3d import Youbots3DConfig, run_one
from coopctrl.sim.metrics import run_metrics
from coopctrl.sim.recording import MESSAGE_DEFINITIONS, recording_topics, typestore


@pytest.fixture(scope="module")
def youbots_run():
    """A short youbots-3d run logged at every step (1 kHz)."""
    return run_one(Youbots3DConfig(duration=1.5, log_every=1), "deviated")


@pytest.fixture(scope="module")
def recording(youbots_run, tmp_path_factory):
    run = youbots_run
    path = tmp_path_factory.mktemp("rec") / "run.mcap"
    cc.write_recording(path, run.log, run.plant.robots, run.plant.grasps,
                       trajectory=run.trajectory, attachments={"metrics.json": b"{}"})  # fmt: skip
    return path


def _youbots_robots():
    return [cc.load_robot("youbot", "leader/"), cc.load_robot("youbot", "follower/")]


def _log_fields_equal(a, b) -> list[str]:
    """The fields of two logs that differ (arrays to the bit, NaN equal to NaN)."""
    differ = []
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if f.name == "filters":
            same = [repr(v) for v in x] == list(y)
        elif isinstance(x, np.ndarray):
            same = x.shape == y.shape and np.array_equal(x, y, equal_nan=True)
        elif isinstance(x, (list, tuple)) and x and isinstance(x[0], np.ndarray):
            same = len(x) == len(y) and all(np.array_equal(u, v) for u, v in zip(x, y))
        else:
            same = x == y
        if not same:
            differ.append(f.name)
    return differ


def test_load_run_gives_the_log_and_the_metrics_bit_for_bit(youbots_run, recording):
    back = cc.load_run(recording)
    assert _log_fields_equal(youbots_run.log, back.log) == []
    assert back.metrics() == run_metrics(youbots_run.log, youbots_run.trajectory)
    assert back.attachments == {"metrics.json": b"{}"}
    assert back.log.t.size == round(1.5 / 0.001) + 1  # every step: 1 kHz


def test_rosbags_reads_what_was_logged_bit_for_bit(youbots_run, recording):
    """rosbags (its MCAP reader, its CDR) decodes every message; the arrays equal the log's,
    and re-serialized by rosbags every message is the bytes coopctrl wrote."""
    log = youbots_run.log
    store = get_typestore(Stores.ROS2_JAZZY)  # coopctrl's types: learnt from the file
    topics: dict[str, list] = {}
    with AnyReader([recording], default_typestore=store) as reader:
        for conn, stamp, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            assert reader.typestore.serialize_cdr(msg, conn.msgtype) == bytes(raw)
            topics.setdefault(conn.topic, []).append((stamp, msg))
    assert set(topics) == set(recording_topics(youbots_run.plant.robots))
    states = topics["/leader/joint_states"]
    assert np.array_equal([m.position for _, m in states], log.q[:, :8])
    assert np.array_equal([m.velocity for _, m in states], log.v[:, :8])
    assert np.array_equal([m.effort for _, m in states], log.tau[0])
    assert list(states[0][1].name) == list(youbots_run.plant.robots[0].model.names[1:])
    wrench = [m.wrench for _, m in topics["/follower/wrench/measured"]]
    read = [[w.force.x, w.force.y, w.force.z, w.torque.x, w.torque.y, w.torque.z] for w in wrench]
    assert np.array_equal(read, log.wrench_read[:, 1], equal_nan=True)
    obj = [m for _, m in topics["/object/state"]]
    assert np.array_equal([m.time for m in obj], log.t)
    assert np.array_equal([m.rotation for m in obj], log.R_o.reshape(-1, 9))
    follower = [m for _, m in topics["/follower/controller_state"]]
    assert np.array_equal([m.xi for m in follower], log.xi[:, 1], equal_nan=True)
    assert np.array_equal([m.rho for m in follower], log.rho[:, 1])
    assert np.isnan(topics["/leader/controller_state"][0][1].xi).all()  # the leader has none
    stamps = [s for s, _ in states]
    assert stamps == [round(t * 1e9) for t in log.t]  # simulated time [ns]
    tf = topics["/tf"][10][1].transforms
    assert [(x.header.frame_id, x.child_frame_id) for x in tf] == [
        ("world", "object"), ("world", "leader/base"), ("world", "follower/base")
    ]  # fmt: skip
    t = tf[0].transform
    assert np.array_equal([t.translation.x, t.translation.y, t.translation.z, t.rotation.x,
                           t.rotation.y, t.rotation.z, t.rotation.w], log.q[10, -7:])  # fmt: skip
    static = topics["/tf_static"]
    assert len(static) == 1 and [x.child_frame_id for x in static[0][1].transforms] == [
        "leader/grasp", "follower/grasp"
    ]  # fmt: skip


#: The ROS 2 (Jazzy) definitions of the standard messages a recording uses and of those they
#: hold, field by field, as the distribution's .msg files declare them (an independent record of
#: what rosbags' type store holds; types without their package).
ROS2_FIELDS = {
    "JointState": [("Header", "header"), ("string[]", "name"), ("float64[]", "position"),
                   ("float64[]", "velocity"), ("float64[]", "effort")],
    "WrenchStamped": [("Header", "header"), ("Wrench", "wrench")],
    "PoseStamped": [("Header", "header"), ("Pose", "pose")],
    "TFMessage": [("TransformStamped[]", "transforms")],
    "Header": [("Time", "stamp"), ("string", "frame_id")],
    "Time": [("int32", "sec"), ("uint32", "nanosec")],
    "Wrench": [("Vector3", "force"), ("Vector3", "torque")],
    "Vector3": [("float64", "x"), ("float64", "y"), ("float64", "z")],
    "Pose": [("Point", "position"), ("Quaternion", "orientation")],
    "Point": [("float64", "x"), ("float64", "y"), ("float64", "z")],
    "Quaternion": [("float64", "x"), ("float64", "y"), ("float64", "z"), ("float64", "w")],
    "TransformStamped": [("Header", "header"), ("string", "child_frame_id"),
                         ("Transform", "transform")],
    "Transform": [("Vector3", "translation"), ("Quaternion", "rotation")],
}  # fmt: skip


def _fields(text: str) -> list[tuple[str, str]]:
    out = []
    for line in text.splitlines():
        line = line.split("#")[0].strip()
        if line and "=" not in line:
            kind, name = line.split()[:2]
            out.append((kind.split("/")[-1], name))  # Wrench or geometry_msgs/Wrench
    return out


def _definitions(name: str, text: str) -> dict[str, list]:
    """A schema's message and every message it holds: short name -> fields."""
    sections = text.split("=" * 80 + "\n")
    out = {name.split("/")[-1]: _fields(sections[0])}
    for section in sections[1:]:
        head, _, body = section.partition("\n")
        out[head.removeprefix("MSG: ").split("/")[-1]] = _fields(body)
    return out


def test_every_schema_is_the_distributions_and_decodes_with_mcap_ros2(youbots_run, recording):
    seen = {}
    with recording.open("rb") as handle:
        reader = make_reader(handle, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        for schema in summary.schemas.values():
            assert schema.encoding == "ros2msg"
            seen[schema.name] = schema.data.decode()
        assert {c.message_encoding for c in summary.channels.values()} == {"cdr"}
        assert reader.get_header().profile == "ros2"
        counts = {}
        for _, channel, _, decoded in reader.iter_decoded_messages(log_time_order=True):
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if channel.topic == "/follower/controller_state" and counts[channel.topic] == 7:
                assert np.array_equal(decoded.pose_error, youbots_run.log.errors[6, 1])
                assert decoded.safe_mode is False
    rows = youbots_run.log.t.size
    assert counts.pop("/tf_static") == 1 and set(counts.values()) == {rows}
    checked = set()
    for name, text in seen.items():
        for short, fields in _definitions(name, text).items():
            if short in ROS2_FIELDS:
                assert fields == ROS2_FIELDS[short], (name, short)
                checked.add(short)
    assert checked == set(ROS2_FIELDS)
    folder = Path(cc.__file__).parent / "msg"
    for name, filename in MESSAGE_DEFINITIONS.items():  # coopctrl's: the shipped .msg files
        ours = _definitions(name, seen[name])[name.split("/")[-1]]
        assert ours == _fields((folder / filename).read_text())


def test_a_users_loop_records_with_the_public_api(tmp_path):
    """examples/robot_loop.py's loop, recorded by cc.Recorder; an exception writes nothing."""
    from coopctrl.scenarios.youbots3d import build

    setup = build(Youbots3DConfig(duration=0.3), "exact")
    plant, controllers = setup.plant, setup.controllers
    path = tmp_path / "loop.mcap"
    wrenches = plant.last_wrenches
    with cc.Recorder(path, plant, trajectory=setup.trajectory) as rec:
        for k in range(300):
            t = k * plant.dt
            readings = [wrenches[i].copy() for i in range(2)]
            torques = [c.step(t, *plant.robot_state(i), readings[i])
                       for i, c in enumerate(controllers)]  # fmt: skip
            rec.record(t, controllers, readings, torques)
            wrenches = plant.step(torques)
    back = cc.load_run(path)
    assert _log_fields_equal(rec.log, back.log) == []
    assert back.log.t.size == 300 and np.isfinite(back.log.rho[:, 1]).all()
    with pytest.raises(cc.DimensionError, match=r"readings must be one wrench"):
        cc.Recorder(tmp_path / "x.mcap", plant).record(0.3, controllers, readings[:1], torques)
    with pytest.raises(cc.ConfigurationError, match="compression must be one of"):
        cc.Recorder(tmp_path / "x.mcap", plant, compression="gzip")
    broken = tmp_path / "broken.mcap"
    with pytest.raises(RuntimeError), cc.Recorder(broken, plant) as rec:
        rec.record(0.3, controllers, readings, torques)
        raise RuntimeError("the loop failed")
    assert not broken.exists() and list(tmp_path.iterdir()) == [path]


def test_a_recording_that_fails_on_the_way_leaves_nothing(youbots_run, tmp_path, monkeypatch):
    from coopctrl import _mcap

    run = youbots_run
    target = tmp_path / "run.mcap"
    target.write_bytes(b"the previous recording")

    def full_disk(self):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(_mcap.RowWriter, "finish", full_disk)
    with pytest.raises(OSError):
        cc.write_recording(target, run.log, run.plant.robots, run.plant.grasps)
    assert target.read_bytes() == b"the previous recording"
    assert [p.name for p in tmp_path.iterdir()] == ["run.mcap"]


def test_decimation_and_compressions(youbots_run, tmp_path):
    run = youbots_run
    sizes = {}
    for compression in ("zstd", "lz4", "none"):
        path = tmp_path / f"{compression}.mcap"
        cc.write_recording(path, run.log, run.plant.robots, run.plant.grasps, every=10,
                           compression=compression)  # fmt: skip
        back = cc.load_run(path)
        assert np.array_equal(back.log.t, run.log.t[::10])
        assert np.array_equal(back.log.q, run.log.q[::10])
        sizes[compression] = path.stat().st_size
    assert sizes["zstd"] < sizes["none"] and sizes["lz4"] < sizes["none"]


def test_bad_input_is_one_clear_error(youbots_run, tmp_path):
    run = youbots_run
    args = (run.log, run.plant.robots, run.plant.grasps)
    with pytest.raises(cc.ConfigurationError, match="every must be an integer >= 1"):
        cc.write_recording(tmp_path / "a.mcap", *args, every=0)
    with pytest.raises(cc.ConfigurationError, match="compression must be one of"):
        cc.write_recording(tmp_path / "a.mcap", *args, compression="gzip")
    with pytest.raises(cc.ConfigurationError, match="leader must be a robot index"):
        cc.write_recording(tmp_path / "a.mcap", *args, leader=2)
    with pytest.raises(cc.RecordingError, match="no such file"):
        cc.load_run(tmp_path / "missing.mcap")
    (tmp_path / "text.mcap").write_text("not a recording")
    with pytest.raises(cc.RecordingError, match="not an MCAP file"):
        cc.load_run(tmp_path / "text.mcap")
    assert not (tmp_path / "a.mcap").exists()


def test_a_recording_of_other_robots_is_refused_naming_the_topic(youbots_run, tmp_path):
    """A file whose messages do not have the layout its metadata describes (another robot's
    joint names): RecordingError naming the topic, not arrays of garbage."""
    from mcap.writer import Writer

    run = youbots_run
    good = tmp_path / "good.mcap"
    cc.write_recording(good, run.log, run.plant.robots, run.plant.grasps, every=50)
    bad = tmp_path / "bad.mcap"
    with good.open("rb") as src, bad.open("wb") as dst:
        reader = make_reader(src)
        out = Writer(dst)
        out.start(profile="ros2")
        summary = reader.get_summary()
        schemas = {sid: out.register_schema(s.name, s.encoding, s.data)
                   for sid, s in summary.schemas.items()}  # fmt: skip
        channels = {cid: out.register_channel(c.topic, c.message_encoding,
                                              schemas[c.schema_id], c.metadata)
                    for cid, c in summary.channels.items()}  # fmt: skip
        for _, channel, message in reader.iter_messages():
            data = message.data
            if channel.topic == "/leader/joint_states":
                data = data.replace(b"leader/base_x", b"leader/base_X")
            out.add_message(channels[channel.id], message.log_time, data, message.publish_time)
        for record in reader.iter_metadata():
            out.add_metadata(record.name, record.metadata)
        out.finish()
    assert cc.load_run(good).log.t.size == run.log.t[::50].size
    with pytest.raises(cc.RecordingError, match="/leader/joint_states"):
        cc.load_run(bad)


def test_coopctrl_message_types_register_in_rosbags(tmp_path):
    store = typestore()
    for name in MESSAGE_DEFINITIONS:
        assert name in store.types
    text = store.generate_msgdef("coopctrl_msgs/msg/ControllerState")[0]
    assert "float64[6] xi" in text and "std_msgs/Header header" in text


def test_trajectory_poses_are_evaluate_to_the_bit():
    from coopctrl.scenarios.youbots3d import scenario_geometry

    path = scenario_geometry(Youbots3DConfig())[3]
    times = np.linspace(-1.0, 16.0, 301)
    p, R = path.poses(times)
    loop_p, loop_R = cc.SE3Trajectory.poses(path, times)  # the base class's loop of evaluate
    assert np.array_equal(p, loop_p) and np.array_equal(R, loop_R)
    with pytest.raises(cc.ConfigurationError, match="times must be finite"):
        path.poses([0.0, np.nan])


def test_metadata_says_the_robots_and_the_run(recording):
    with recording.open("rb") as handle:
        (record,) = [m for m in make_reader(handle).iter_metadata() if m.name == "coopctrl"]
    run = json.loads(record.metadata["run"])
    assert run["format"] == "coopctrl-run/1" and run["ros_distro"] == "jazzy"
    assert [r["namespace"] for r in run["robots"]] == ["leader", "follower"]
    assert run["run"]["engine"] == "pinocchio"


@pytest.mark.parametrize("plant", ["pinocchio", "mujoco"])
def test_the_cli_records_every_run_and_its_metrics_come_back(plant, tmp_path):
    """``youbots-3d --record`` at 1 kHz (log_every 1) on both plants: each run's recording
    gives back the metrics ``metrics.json`` holds, to the bit."""
    if plant == "mujoco":
        pytest.importorskip("mujoco")
    from coopctrl.cli import main

    config = tmp_path / "c.toml"
    config.write_text("log_every = 1\n")
    out = tmp_path / "out"
    assert main(["youbots-3d", "--plant", plant, "--duration", "1.5", "--config", str(config),
                 "--out", str(out), "--record", "--quiet"]) == 0  # fmt: skip
    metrics = json.loads((out / "metrics.json").read_text())["runs"]
    assert sorted(p.stem for p in out.glob("*.mcap")) == sorted(metrics)
    layout = json.loads((out / "foxglove_layout.json").read_text())
    assert layout == cc.sim.recording.foxglove_layout(_youbots_robots())
    for name, saved in metrics.items():
        run = cc.load_run(out / f"{name}.mcap")
        again = run.metrics()
        assert again["plant"] == plant and run.log.t.size == 1501
        common = set(again) & set(saved)
        assert len(common) >= 12
        assert {k: again[k] for k in common} == {k: saved[k] for k in common}, name
        assert json.loads(run.attachments["metrics.json"]) == saved


def test_a_run_killed_while_it_writes_leaves_the_previous_set(tmp_path):
    """kill -9 once the result set is being written (recordings included): --out keeps the
    previous set whole, no recording half-written in it."""
    import os
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "out"
    out.mkdir()
    (out / "metrics.json").write_text('{"previous": true}\n')
    proc = subprocess.Popen(
        [sys.executable, "-m", "coopctrl.cli", "youbots-3d", "--duration", "1", "--out",
         str(out), "--record", "--quiet"], stderr=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 240
        while not list(tmp_path.glob(".out.staging-*")) and proc.poll() is None:
            assert time.monotonic() < deadline
            time.sleep(0.001)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait()
    assert proc.returncode == -signal.SIGKILL, "the run ended before it could be killed"
    assert [p.name for p in out.iterdir()] == ["metrics.json"]
    assert json.loads((out / "metrics.json").read_text()) == {"previous": True}


def test_the_foxglove_layout_plots_numbers_of_the_recording(youbots_run, recording):
    """Every series of the layout, a Foxglove message path, evaluated on a message rosbags
    decodes from the recording, is a number; its 3-D panel follows a frame the TF has."""
    import re

    layout = cc.sim.recording.foxglove_layout(youbots_run.plant.robots)
    first = {}
    with AnyReader([recording], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        for conn, _, raw in reader.messages():
            first.setdefault(conn.topic, reader.deserialize(raw, conn.msgtype))
    series = [p["value"] for panel in layout["configById"].values() for p in panel.get("paths", [])]
    assert len(series) == 3 + 6 + 2 + 2 + 2
    for path in series:
        topic, _, fields = path.partition(".")
        value = first[topic]
        for name, index in re.findall(r"(\w+)(?:\[(\d+)\])?", fields):
            value = getattr(value, name)
            value = value[int(index)] if index else value
        assert isinstance(value, (float, np.floating)), path
    frames = {t.header.frame_id for t in first["/tf"].transforms}
    assert layout["configById"]["3D!scene"]["followTf"] in frames
    panels = set(layout["configById"])
    assert panels == set(re.findall(r"\w+!\w+", json.dumps(layout["layout"])))


SHIPPED = Path(__file__).resolve().parent.parent / "docs" / "recordings"


def test_the_shipped_recording_gives_back_its_metrics_and_draws_the_readme_picture(tmp_path):
    """docs/recordings/youbots3d_deviated.mcap (made by docs/make_figures.sh: the log's rows
    decimated by 4, 25 Hz) holds the run it says: its run-level figures are the attached
    metrics.json's, those of its rows near them (a decimated log's largest errors are at most
    the full log's); the README's picture is drawn from it by docs/plot_recording.py."""
    import subprocess
    import sys

    run = cc.load_run(SHIPPED / "youbots3d_deviated.mcap")
    saved = json.loads(run.attachments["metrics.json"])
    again = run.metrics()
    for key in ("plant", "peak_effort_ratio", "saturated_samples", "sensor_faults", "wall_time_s"):
        assert again[key] == saved[key], key
    for key in ("max_abs_xi", "tracking_error_final_position", "constraint_error_max"):
        assert 0.8 * saved[key] <= again[key] <= saved[key], key
    assert np.allclose(np.diff(run.log.t), 0.04)  # every 4th row of a 100 Hz log
    assert json.loads(run.attachments["config.json"])["deviation"] > 0
    layout = json.loads((SHIPPED / "foxglove_layout.json").read_text())
    assert layout == cc.sim.recording.foxglove_layout(_youbots_robots())
    out = tmp_path / "recording.png"
    script = SHIPPED.parent / "plot_recording.py"
    subprocess.run([sys.executable, str(script), str(SHIPPED / "youbots3d_deviated.mcap"),
                    str(out)], check=True, timeout=300)  # fmt: skip
    assert out.stat().st_size > 50_000


def test_the_1d_study_records_its_runs_on_the_x_axis(tmp_path):
    """paper-1d --record: each run as robots on the x axis; read back, its log is the run's
    (Paper1DRun.log) to the bit, and its e/rho gives the study's max |e/rho|."""
    from coopctrl.cli import main
    from coopctrl.scenarios.paper1d import Paper1DConfig, run_paper_1d

    config = tmp_path / "c.toml"
    config.write_text("duration = 2.0\nforce_dropout_rate = 0.01\n")
    out = tmp_path / "out"
    assert main(["paper-1d", "--config", str(config), "--out", str(out), "--record",
                 "--record-every", "5", "--quiet"]) == 0  # fmt: skip
    study = run_paper_1d(Paper1DConfig(duration=2.0, force_dropout_rate=0.01))
    for name, run in study.runs.items():
        back = cc.load_run(out / f"{name}.mcap")
        full = run.log()
        assert back.log.engine == "line" and np.array_equal(back.log.t, full.t[::5])
        for field in ("q", "v", "wrench_true", "wrench_read", "errors", "xi", "rho",
                      "sensor_faults"):  # fmt: skip
            assert np.array_equal(getattr(back.log, field), getattr(full, field)[::5],
                                  equal_nan=True), (name, field)  # fmt: skip
        assert np.array_equal(back.log.tau[1], run.result.U[::5, 1:2])
        lost = np.isnan(run.result.F_read)
        assert lost.sum() == run.result.sensor_faults.sum() > 0  # the dropouts are NaN
        if run.estimator == "proposed":
            assert np.nanmax(np.abs(full.xi)) == run.metrics["max_abs_xi"]


def test_the_mujoco_studies_record_their_runs(tmp_path):
    """crosscheck (both engines side by side), compliance (a run per weld) and grasp-friction
    (each run that ended) --record: every run a recording that load_run reads back as the
    engine's run, with the study's row or metrics attached."""
    pytest.importorskip("mujoco")
    from coopctrl.cli import main

    studies = {
        "crosscheck": ([], {"pinocchio-exact", "pinocchio-deviated", "mujoco-exact",
                            "mujoco-deviated"}),
        "compliance": ([], {"mujoco-default", "tc-20-ms", "tc-10-ms", "tc-5-ms",
                            "tc-2-ms-most-rigid"}),
        "grasp-friction": (["--mu", "0.3"], {"mu-0.3-none", "mu-0.3-rule-of-thumb",
                                             "mu-0.3-friction-qp", "weld"}),
    }  # fmt: skip
    for command, (extra, names) in studies.items():
        out = tmp_path / command
        assert main([command, "--duration", "0.5", "--out", str(out), "--record", "--quiet",
                     *extra]) == 0  # fmt: skip
        assert {p.stem for p in out.glob("*.mcap")} == names, command
        assert (out / "foxglove_layout.json").is_file()
        for name in names:
            run = cc.load_run(out / f"{name}.mcap")
            engine = "pinocchio" if name.startswith("pinocchio") else "mujoco"
            assert run.log.engine == engine and run.log.t[-1] == 0.5, (command, name)
            assert json.loads(run.attachments["metrics.json"])
