"""Run logs: csa.Tick codec, MCAP and RRD round trips, truncation, killed runs."""

from __future__ import annotations

import itertools
import json
import os
import signal
import subprocess
import sys
import textwrap
from collections import Counter

import numpy as np
import pytest

from csa_cli.errors import CsaError
from csa_cli.logs import schema as S
from csa_cli.logs.logger import RunLogger, write_logs
from csa_cli.logs.mcap_read import check_mcap, read_mcap
from csa_cli.logs.synthetic import LINK_NAMES, Window, synthetic_run, tick_records
from csa_cli.logs.tickcodec import MESSAGE_SIZE, decode_block, decode_generic, encode_block

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
NUMERIC = [f.name for f in S.NUMERIC_FIELDS]
WINDOWS = [Window(0.4, 0.9, (0.3, -0.1, 0.0), (0.04, 0.0, 0.0))]


@pytest.fixture(scope="module")
def run():
    return synthetic_run(3.0, windows=WINDOWS, seed=3)


def log_run(logger, run):
    """The synthetic run through ``logger.tick``, a gripper event at 1.2 s, then close."""
    for t, rec in tick_records(run):
        logger.tick(t, rec)
        if t == 1.2:
            logger.event(t, "gripper", {"open": True})
    logger.close(run.summary)


@pytest.fixture(scope="module")
def logged(tmp_path_factory, run):
    """The synthetic run written tick by tick through RunLogger, as csa run does."""
    d = tmp_path_factory.mktemp("run") / "r"
    logger = RunLogger(d, run.config, run.scene, start_time_ns=1_700_000_000_000_000_000)
    log_run(logger, run)
    return d


def expected_column(run, name):
    v = run.ticks[name]
    if name == "mode":
        return np.array([S.MODES.index(m) for m in v])
    return np.asarray(v)


def assert_ticks_equal(cols, run, n=None):
    for name in NUMERIC:
        want = expected_column(run, name)[:n]
        np.testing.assert_array_equal(np.asarray(cols[name]), want, err_msg=name)


# --- codec ------------------------------------------------------------------------


def test_tick_codec_round_trip_is_exact(run):
    cols = {k: expected_column(run, k) for k in NUMERIC}
    data = encode_block(cols)
    assert len(data) == MESSAGE_SIZE * len(cols["t"])
    back = decode_block(data)
    assert back is not None
    assert_ticks_equal(back, run)
    assert back["edge_clamped"].sum() == np.count_nonzero(cols["flags"] & 1)


def test_generic_decoder_reads_the_same_and_other_encoders(run):
    cols = {k: expected_column(run, k)[:50] for k in NUMERIC}
    data = encode_block(cols)
    msgs = [data[i * MESSAGE_SIZE : (i + 1) * MESSAGE_SIZE] for i in range(50)]
    back = decode_generic(msgs)
    for name in NUMERIC:
        np.testing.assert_array_equal(back[name], cols[name], err_msg=name)
    # a minimal message from another encoder: only t (field 1) and segment (field 2)
    other = b"\x09" + np.float64(2.5).tobytes() + b"\x15" + np.int32(-3).tobytes()
    assert decode_block(other) is None
    g = decode_generic([other])
    assert g["t"][0] == 2.5 and g["segment"][0] == -3 and g["force_measured"][0] == 0.0
    assert np.isnan(g["tau"][0]).all() and np.isnan(g["q"][0]).all()  # no values: NaN


def test_a_log_from_before_a_field_was_added_reads_it_as_nan(run):
    """csa.Tick before ``tau`` (field 41): the same messages without it read back with
    every other field as written and tau NaN (docs/formats.md: fields are only added)."""
    from csa_cli.logs.tickcodec import TICK_DTYPE

    cols = {k: expected_column(run, k)[:20] for k in NUMERIC}
    data = encode_block(cols)
    start = TICK_DTYPE.fields["_h_tau"][1]
    end = TICK_DTYPE.fields["tau"][1] + 7 * 8
    old = [m[:start] + m[end:] for m in (data[i * MESSAGE_SIZE : (i + 1) * MESSAGE_SIZE]
                                         for i in range(20))]  # fmt: skip
    assert old[0][:start] == data[:start] and len(old[0]) == MESSAGE_SIZE - (end - start)
    assert decode_block(b"".join(old)) is None
    back = decode_generic(old)
    assert np.isnan(back["tau"]).all()
    for name in NUMERIC:
        if name != "tau":
            np.testing.assert_array_equal(back[name], cols[name], err_msg=name)


def test_protobuf_schema_decodes_with_mcap_protobuf_support(logged, run):
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    seen = Counter()
    with open(logged / "log.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _s, ch, _m, msg in reader.iter_decoded_messages(
            topics=[S.TOPIC_TICK, S.TOPIC_TF, S.TOPIC_SCENE, S.TOPIC_PATH]
        ):
            seen[ch.topic] += 1
            if ch.topic == S.TOPIC_TICK and seen[ch.topic] == 1501:
                assert msg.t == run.ticks["t"][1500]
                assert list(msg.q) == list(run.ticks["q"][1500])
                assert msg.mode == 1  # SURFACE
            if ch.topic == S.TOPIC_TF and seen[ch.topic] == 1:
                frames = [tf.child_frame_id for tf in msg.transforms]
                assert frames[: len(LINK_NAMES)] == list(LINK_NAMES)
                assert "tool" in frames
            if ch.topic == S.TOPIC_SCENE:
                ids = [e.id for e in msg.entities]
                assert ids == ["workpiece", "surface"]
                assert len(msg.entities[0].triangles[0].points) == len(run.scene.workpiece.vertices)
    assert seen[S.TOPIC_TICK] == 3000
    assert seen[S.TOPIC_TF] == 150  # 50 Hz over 3 s
    assert seen[S.TOPIC_PATH] >= 6  # 2 Hz


# --- MCAP round trip -----------------------------------------------------------------


def test_mcap_round_trip_every_channel(logged, run):
    chk = check_mcap(logged / "log.mcap")
    assert chk.ok, str(chk)
    assert chk.topics[S.TOPIC_TICK] == 3000
    assert chk.topics[S.TOPIC_FORCE] == 30  # 10 Hz
    assert chk.n_chunks > 1
    data = read_mcap(logged / "log.mcap")
    assert data.complete and not data.warnings
    assert data.config == run.config
    assert data.summary == run.summary
    assert data.link_names == LINK_NAMES
    assert_ticks_equal(data.ticks, run)
    assert list(data.ticks["segment_name"][[0, -1]]) == ["approach", "polish"]
    assert [(s["segment"], s["mode"], s["correction_variables"]) for s in data.segments] == [
        (0, "free", ["x", "y", "z"]),
        (1, "surface", ["u", "v", "force"]),
    ]
    assert [(e.t, e.name, e.detail) for e in data.events] == [(1.2, "gripper", {"open": True})]


def test_export_and_streaming_write_the_same_ticks(tmp_path, run, logged):
    write_logs(
        tmp_path / "x", run.config, run.scene, run.ticks, run.events, run.summary, formats=("mcap",)
    )
    a = read_mcap(tmp_path / "x" / "log.mcap")
    b = read_mcap(logged / "log.mcap")
    for name in NUMERIC:
        np.testing.assert_array_equal(a.ticks[name], b.ticks[name], err_msg=name)
    assert not (tmp_path / "x" / "log.rrd").exists()


def test_mcap_log_times_are_start_plus_t(logged):
    from mcap.reader import make_reader

    with open(logged / "log.mcap", "rb") as f:
        reader = make_reader(f)
        stats = reader.get_summary().statistics
        times = [m.log_time for _s, _c, m in reader.iter_messages(topics=[S.TOPIC_TICK])]
    assert times[0] == 1_700_000_000_000_000_000
    assert times[-1] - times[0] == 2_999_000_000
    assert np.all(np.diff(times) > 0)
    assert stats.message_start_time == times[0]


# --- truncation and killed runs --------------------------------------------------------


def test_truncated_mcap_reads_up_to_last_chunk(logged, run, tmp_path):
    raw = (logged / "log.mcap").read_bytes()
    for frac in (0.5, 0.8):
        p = tmp_path / f"cut{frac}.mcap"
        p.write_bytes(raw[: int(len(raw) * frac)])
        chk = check_mcap(p)
        assert not chk.ok and chk.truncated
        data = read_mcap(p)
        assert not data.complete
        assert any("truncated" in w for w in data.warnings)
        n = data.n_ticks
        assert 0 < n < 3000
        assert_ticks_equal(data.ticks, run, n)  # a prefix, every value intact


def test_corrupt_chunk_is_reported(logged, tmp_path):
    raw = bytearray((logged / "log.mcap").read_bytes())
    raw[len(raw) // 3] ^= 0xFF
    p = tmp_path / "bad.mcap"
    p.write_bytes(bytes(raw))
    chk = check_mcap(p)
    assert not chk.ok
    assert chk.problems


def test_killed_run_keeps_its_chunks(tmp_path):
    d = tmp_path / "killed"
    script = textwrap.dedent(f"""
        import os, signal, sys
        sys.path.insert(0, {ROOT!r})
        from csa_cli.logs.logger import RunLogger
        from csa_cli.logs.synthetic import synthetic_run, tick_records
        run = synthetic_run(6.0)
        logger = RunLogger({str(d)!r}, run.config, run.scene)
        for t, rec in tick_records(run):
            logger.tick(t, rec)
            if t >= 5.5:
                os.kill(os.getpid(), signal.SIGKILL)
    """)
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, timeout=120)
    assert proc.returncode == -signal.SIGKILL
    data = read_mcap(d / "log.mcap")
    assert not data.complete
    assert data.config["condition"] == "corrective"
    assert 1000 <= data.n_ticks <= 5500
    np.testing.assert_allclose(np.diff(data.ticks["t"]), 1e-3, atol=1e-12)


def test_close_twice_and_context_manager_on_error(tmp_path, run):
    with pytest.raises(RuntimeError):
        with RunLogger(tmp_path / "c", run.config, run.scene, formats=("mcap",)) as lg:
            for t, rec in list(tick_records(run))[:1500]:
                lg.tick(t, rec)
            raise RuntimeError("operator pressed stop")
    lg.close({"late": True})  # no effect after close
    data = read_mcap(tmp_path / "c" / "log.mcap")
    assert data.n_ticks == 1500 and data.summary is None and not data.complete
    assert data.events[-1].name == "aborted"
    assert check_mcap(tmp_path / "c" / "log.mcap").ok


def test_unknown_tick_field_and_bad_shape_are_rejected(tmp_path, run):
    lg = RunLogger(tmp_path / "u", run.config, formats=("mcap",))
    with pytest.raises(ValueError, match="unknown tick field"):
        lg.tick(0.0, forse_measured=1.0)
    lg2 = RunLogger(tmp_path / "v", run.config, formats=("mcap",))
    lg2.tick(0.0, input=np.zeros(2))
    with pytest.raises(ValueError, match="input"):
        lg2.close({})


def test_mesh_world_vertices_agree_with_scipy():
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(5)
    verts = rng.normal(size=(40, 3))
    quat = rng.normal(size=4) * 3.0  # not unit: normalised, as scipy does
    pose = np.concatenate([[0.4, -0.2, 0.1], quat])
    want = Rotation.from_quat(quat).apply(verts) + pose[:3]
    np.testing.assert_allclose(S.Mesh(verts, np.zeros((0, 3)), pose).world_vertices(), want,
                               rtol=0, atol=1e-12)  # fmt: skip


def test_tf_messages_decode_as_the_sdks_own():
    """/tf is encoded by hand (mcap_write._frame_transforms): a protobuf decoder reads the
    same FrameTransforms as from the SDK's encoding of the same values (bar -0.0, which the
    SDK leaves out as a default, so it reads back as +0.0; written here, it keeps its sign)."""
    from foxglove import messages as fm
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    from csa_cli.logs.mcap_write import _frame_transforms, _tf_schema

    pool = descriptor_pool.DescriptorPool()
    for f in descriptor_pb2.FileDescriptorSet.FromString(_tf_schema().data).file:
        pool.Add(f)
    cls = message_factory.GetMessageClass(pool.FindMessageTypeByName("foxglove.FrameTransforms"))
    frames = [
        ("panda_link1", [0.1, -2.0, 3.0], [0.0, 0.0, 0.0, 1.0]),
        ("tool_commanded", [1e-300, 2.5, -7.25], [0.5, -0.5, 0.5, 0.5]),
        ("x" * 200, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0]),  # a long name, all zeros
    ]
    for sec, nsec in ((1_700_000_123, 456_789), (0, 0), (5, 999_999_999)):
        sdk = fm.FrameTransforms(transforms=[
            fm.FrameTransform(
                timestamp=fm.Timestamp(sec=sec, nsec=nsec), parent_frame_id="world",
                child_frame_id=name, translation=fm.Vector3(x=p[0], y=p[1], z=p[2]),
                rotation=fm.Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]),
            ) for name, p, q in frames
        ])  # fmt: skip
        ours = _frame_transforms(sec, nsec, [(name, p + q) for name, p, q in frames])
        assert cls.FromString(ours) == cls.FromString(sdk.encode())


def test_force_arrow_quaternion_turns_x_onto_the_force():
    from scipy.spatial.transform import Rotation

    from csa_cli.logs.mcap_write import _quat_from_x

    rng = np.random.default_rng(2)
    dirs = [d / np.linalg.norm(d) for d in rng.normal(size=(20, 3))]
    for d in [*dirs, np.array([1.0, 0, 0]), np.array([-1.0, 0, 0]), np.array([0, 0, -1.0])]:
        q = _quat_from_x(d.tolist())
        assert abs(np.linalg.norm(q) - 1) < 1e-12
        np.testing.assert_allclose(Rotation.from_quat(q).apply([1.0, 0, 0]), d, atol=1e-12)


def test_missing_fields_are_defaults(tmp_path):
    lg = RunLogger(tmp_path / "m", {"condition": "manual"}, formats=("mcap",))
    for i in range(10):
        lg.tick(i * 1e-3, force_measured=float(i))
    lg.close({"passed": True})
    data = read_mcap(tmp_path / "m" / "log.mcap")
    np.testing.assert_array_equal(data.ticks["force_measured"], np.arange(10.0))
    assert np.all(np.isnan(data.ticks["hand_position"]))
    assert np.all(data.ticks["segment"] == 0)


# --- Rerun ---------------------------------------------------------------------------


def test_rrd_round_trip(logged, run):
    from rerun.chunk import RrdReader

    reader = RrdReader(str(logged / "log.rrd"))
    rows = Counter()
    config_text = None
    input_values = []
    for chunk in reader.stream():
        rows[chunk.entity_path] += chunk.num_rows
        if chunk.entity_path == "/config":
            batch = chunk.to_record_batch()
            col = [c for c in batch.schema.names if c.endswith(":text")][0]
            config_text = batch.column(col).to_pylist()[0][0]
        if chunk.entity_path == "/plots/input" and not chunk.is_static:
            batch = chunk.to_record_batch()
            col = [c for c in batch.schema.names if c.endswith(":scalars")][0]
            times = batch.column("time").to_numpy()
            vals = batch.column(col).to_pylist()
            input_values += list(zip(times, vals, strict=True))
    header = json.loads(config_text)
    assert header["config"] == run.config and header["format"] == S.LOG_FORMAT
    for entity in (
        "/plots/input",
        "/plots/correction",
        "/plots/force/measured",
        "/plots/force/setpoint",
        "/plots/rate",
        "/plots/phase",
        "/plots/segment",
        "/plots/flags",
    ):
        assert rows[entity] >= 3000, entity
    assert rows["/world/tool"] >= 150 and rows["/world/force"] == 150
    for link in LINK_NAMES:
        assert rows[f"/world/robot/{link}"] >= 150
    assert rows["/world/surface"] == 1 and rows["/world/workpiece"] == 1
    pieces = [e for e in rows if e.startswith("/world/path/executed/")]
    assert len(pieces) >= 1 and rows["/summary"] == 1
    input_values.sort(key=lambda tv: tv[0])
    got = np.array([v for _t, v in input_values])
    np.testing.assert_array_equal(got, run.ticks["input"])


def test_rrd_sends_its_time_series_in_batches_of_run_time(tmp_path, monkeypatch):
    """12 s of ticks in 1 s blocks: the plots and transforms go in a few chunks (one per
    rrd.BATCH_S of run time), every tick and pose sample in them, in time order; the
    path in one piece per batch."""
    from rerun.chunk import RrdReader

    from csa_cli.logs import rrd
    from csa_cli.logs.rrd import BATCH_S

    given = []  # the executed path's points the writer was given, block by block
    block = rrd.RrdLogWriter.block

    def spy(self, blk):
        for pts in blk.path_points:
            p = pts["executed"]
            given.append(p[np.all(np.isfinite(p), axis=1)])
        block(self, blk)

    monkeypatch.setattr(rrd.RrdLogWriter, "block", spy)
    long = synthetic_run(12.0, windows=WINDOWS, seed=4)
    d = tmp_path / "batches"
    write_logs(d, long.config, long.scene, long.ticks, long.events, long.summary,
               formats=("rrd",))  # fmt: skip
    chunks, rows, times = Counter(), Counter(), []
    for chunk in RrdReader(str(d / "log.rrd")).stream():
        if chunk.is_static:
            continue
        chunks[chunk.entity_path] += 1
        rows[chunk.entity_path] += chunk.num_rows
        if chunk.entity_path == "/plots/force/measured":
            times.append(chunk.to_record_batch().column("time").to_numpy())
    n_batches = int(np.ceil(12.0 / (BATCH_S + 1.0)))
    for entity in ("/plots/input", "/plots/flags", "/world/tool", "/world/robot/panda_hand"):
        assert chunks[entity] <= n_batches + 1, entity
    assert rows["/plots/input"] == rows["/plots/force/measured"] == 12000
    assert rows["/world/tool"] == rows["/world/force"] == rows["/world/robot/panda_link3"] == 600
    got = np.concatenate(times).astype("timedelta64[ns]").astype(np.int64)
    np.testing.assert_array_equal(got, (long.ticks["t"] * 1e9).astype(np.int64))  # as rerun
    # one piece of each path per batch, each starting where the last one ended, together
    # the path's points as the writer was given them
    pieces = {}
    for chunk in RrdReader(str(d / "log.rrd")).stream():
        if chunk.entity_path.startswith("/world/path/executed/"):
            batch = chunk.to_record_batch()
            col = [c for c in batch.schema.names if c.endswith(":strips")][0]
            pieces[int(chunk.entity_path.rsplit("/", 1)[1])] = np.array(
                batch.column(col).to_pylist()[0][0]
            )
    assert len(pieces) == chunks["/plots/input"]
    strips = [pieces[k] for k in sorted(pieces)]
    for a, b in itertools.pairwise(strips):
        np.testing.assert_array_equal(a[-1], b[0])
    joined = np.concatenate([strips[0]] + [s[1:] for s in strips[1:]])
    np.testing.assert_array_equal(joined, np.concatenate(given).astype(np.float32))  # (f32)
    assert len(joined) > 100


def test_links_passed_only_on_pose_ticks(tmp_path, run):
    """The run computes link poses only when the 50 Hz pose channel needs them."""
    lg = RunLogger(tmp_path / "l", run.config, run.scene, formats=("mcap",))
    last_k = None
    for t, rec in list(tick_records(run))[:1000]:
        k = int(np.floor(t * S.POSE_RATE_HZ + 1e-9))
        rec = dict(rec, links=rec["links"] if k != last_k else None)
        last_k = k
        lg.tick(t, rec)
    lg.close({})
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    with open(tmp_path / "l" / "log.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        tfs = [m for _s, _c, _m, m in reader.iter_decoded_messages(topics=[S.TOPIC_TF])]
    assert len(tfs) == 50
    assert all(len(m.transforms) == len(LINK_NAMES) + 3 for m in tfs)
    want = run.ticks["links"][20 * 7, 3, 0]  # 7th pose sample, link 3, x
    assert tfs[7].transforms[3].translation.x == want


# --- writers in a child process (what csa run uses) ---------------------------------
def test_background_writer_gives_the_same_mcap_byte_for_byte(tmp_path, run, logged):
    d = tmp_path / "bg"
    logger = RunLogger(
        d, run.config, run.scene, start_time_ns=1_700_000_000_000_000_000, background=True
    )
    log_run(logger, run)
    assert (d / "log.mcap").read_bytes() == (logged / "log.mcap").read_bytes()
    data = read_mcap(d / "log.mcap")
    assert data.complete and data.n_ticks == len(run.ticks["t"])
    assert (d / "log.rrd").stat().st_size > 0


def test_background_writer_same_bytes_when_the_last_tick_cuts_a_block(tmp_path, run):
    """close then writes an empty final block, in the child as in the process."""
    recs = list(tick_records(run))[:2002]  # blocks are cut at t = 1.000 s and 2.001 s
    files = []
    for background in (False, True):
        d = tmp_path / f"cut-{background}"
        lg = RunLogger(d, run.config, run.scene, formats=("mcap",), start_time_ns=7,
                       background=background)  # fmt: skip
        for t, rec in recs:
            lg.tick(t, rec)
        lg.close({"passed": True})
        files.append((d / "log.mcap").read_bytes())
    assert files[0] == files[1]
    data = read_mcap(tmp_path / "cut-True" / "log.mcap")
    assert data.complete and data.n_ticks == 2002 and data.summary == {"passed": True}


def test_background_writer_with_a_full_pipe_delivers_every_frame_in_order(
    tmp_path, run, logged, monkeypatch
):
    """The run's thread never waits on the pipe: what does not fit waits in the parent
    and goes with the next frames (here a 4 KiB pipe, so nearly every frame waits)."""
    from csa_cli.logs import worker

    monkeypatch.setattr(worker, "PIPE_BYTES", 4096)
    d = tmp_path / "small-pipe"
    logger = RunLogger(
        d, run.config, run.scene, start_time_ns=1_700_000_000_000_000_000, background=True
    )
    assert logger._remote._pending is not None
    tick = logger.ticker(tuple(next(tick_records(run))[1]))
    waited = 0
    for t, rec in tick_records(run):
        tick(t, *rec.values())
        waited += bool(logger._remote._pending)
        if t == 1.2:
            logger.event(t, "gripper", {"open": True})
    logger.close(run.summary)
    assert waited > 0
    assert (d / "log.mcap").read_bytes() == (logged / "log.mcap").read_bytes()


def test_background_writer_far_behind_makes_the_run_wait(tmp_path, run, logged, monkeypatch):
    """Beyond MAX_PENDING_BYTES waiting in the parent, the run's thread waits for the
    writer (back-pressure) instead of holding ever more; the logs are the same."""
    from csa_cli.logs import worker

    monkeypatch.setattr(worker, "PIPE_BYTES", 4096)
    monkeypatch.setattr(worker, "MAX_PENDING_BYTES", 200_000)
    waits = []
    write = worker.LoggerProcess._write

    def counting_write(self, timeout=None):
        waits.append(timeout is not None and not self._done)
        return write(self, timeout)

    monkeypatch.setattr(worker.LoggerProcess, "_write", counting_write)
    d = tmp_path / "behind"
    logger = RunLogger(
        d, run.config, run.scene, start_time_ns=1_700_000_000_000_000_000, background=True
    )
    tick = logger.ticker(tuple(next(tick_records(run))[1]))
    most = 0
    for t, rec in tick_records(run):
        tick(t, *rec.values())
        most = max(most, logger._remote._pending_bytes())
        if t == 1.2:
            logger.event(t, "gripper", {"open": True})
    logger.close(run.summary)
    assert any(waits)  # the run's thread waited for the writer at least once
    assert most <= 200_000 + 600_000  # the cap, plus at most the frame just handed over
    assert (d / "log.mcap").read_bytes() == (logged / "log.mcap").read_bytes()


def test_background_writer_started_beforehand(tmp_path, run, logged):
    """A child started before the logger (as csa run does, to import while it sets up)
    writes the same bytes; one that is never opened is discarded without a file."""
    from csa_cli.logs.worker import LoggerProcess

    spare = LoggerProcess(("mcap",))
    spare.discard()
    assert spare._proc.returncode is not None
    early = LoggerProcess(("mcap", "rrd"))
    d = tmp_path / "early"
    logger = RunLogger(d, run.config, run.scene, start_time_ns=1_700_000_000_000_000_000,
                       background=True, process=early)  # fmt: skip
    early.discard()  # opened: the logger owns it, nothing happens
    assert early._proc.poll() is None
    log_run(logger, run)
    assert (d / "log.mcap").read_bytes() == (logged / "log.mcap").read_bytes()
    assert sorted(p.name for p in d.iterdir()) == ["log.mcap", "log.rrd"]


def test_background_writer_same_bytes_when_the_field_names_vary(tmp_path, run):
    """Rows whose names differ from the first row's reach the child as mappings."""
    files = []
    for background in (False, True):
        d = tmp_path / f"vary-{background}"
        lg = RunLogger(d, run.config, run.scene, formats=("mcap",), start_time_ns=7,
                       background=background)  # fmt: skip
        for k, (t, rec) in enumerate(list(tick_records(run))[:1500]):
            if k % 7 == 3:
                rec = {n: v for n, v in rec.items() if n not in ("rate", "links")}
            lg.tick(t, rec)
        lg.close({})
        files.append((d / "log.mcap").read_bytes())
    assert files[0] == files[1]
    data = read_mcap(tmp_path / "vary-True" / "log.mcap")
    assert np.isnan(data.ticks["rate"][3]) and data.ticks["rate"][4] == run.ticks["rate"][4]


def test_background_writer_finishes_the_files_of_a_killed_run(tmp_path):
    d = tmp_path / "killed-bg"
    script = textwrap.dedent(f"""
        import os, signal, sys, time
        sys.path.insert(0, {ROOT!r})
        from csa_cli.logs.logger import RunLogger
        from csa_cli.logs.synthetic import synthetic_run, tick_records
        run = synthetic_run(6.0)
        logger = RunLogger({str(d)!r}, run.config, run.scene, formats=("mcap",),
                           background=True)
        for k, (t, rec) in enumerate(tick_records(run)):
            logger.tick(t, rec)
            if k % 10 == 0:
                time.sleep(0.001)  # about 10x real time, like a run
            if t >= 5.5:
                os.kill(os.getpid(), signal.SIGKILL)
    """)
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, timeout=120)
    assert proc.returncode == -signal.SIGKILL
    # the child saw end-of-file on its input and closed the file as an aborted run
    # (subprocess.run returned once the child had released the output pipes): a
    # valid MCAP with its summary section, every block that reached the child
    chk = check_mcap(d / "log.mcap")
    assert chk.ok, chk.problems
    data = read_mcap(d / "log.mcap")
    assert not data.complete and data.summary is None
    assert 3000 <= data.n_ticks <= 5500
    np.testing.assert_allclose(np.diff(data.ticks["t"]), 1e-3, atol=1e-12)


def test_background_writer_failure_is_raised_in_the_run(tmp_path, run):
    d = tmp_path / "fails"
    (d / "log.mcap").mkdir(parents=True)  # the child cannot open a file there
    logger = RunLogger(d, run.config, run.scene, formats=("mcap",), background=True)
    with pytest.raises(CsaError, match=r"log\.mcap: log writer: cannot write the log: IsADir"):
        for t, rec in tick_records(run):
            logger.tick(t, rec)
        logger.close(run.summary)


def test_background_writer_that_cannot_open_fails_wait_ready_before_any_tick(tmp_path, run):
    d = tmp_path / "fails"
    (d / "log.mcap").mkdir(parents=True)
    logger = RunLogger(d, run.config, run.scene, formats=("mcap",), background=True)
    with pytest.raises(CsaError, match=r"log\.mcap: log writer: cannot write the log: IsADir"):
        logger.wait_ready()
    with pytest.raises(CsaError, match=r"log\.mcap: log writer"):  # and again: the same error
        logger.wait_ready()


def test_wait_ready_gives_up_on_a_hung_child_at_once_and_kills_it(tmp_path, run):
    import time

    from csa_cli.logs.worker import LoggerProcess

    proc = LoggerProcess(("mcap",))
    os.kill(proc._proc.pid, signal.SIGSTOP)  # stopped before it could answer
    logger = RunLogger(tmp_path / "hung", run.config, run.scene, formats=("mcap",),
                       background=True, process=proc)  # fmt: skip
    t0 = time.monotonic()
    with pytest.raises(CsaError, match=r"log writer: did not open the logs within 1 s"):
        proc.wait_ready(timeout=1.0)
    assert time.monotonic() - t0 < 30.0  # not FINISH_TIMEOUT_S (300 s) more
    assert proc._proc.returncode == -signal.SIGKILL
    with pytest.raises(CsaError, match="did not open"):  # the run's close: the same error
        logger.close(run.summary)


def test_wait_ready_returns_once_the_child_has_opened_the_logs(tmp_path, run, logged):
    d = tmp_path / "ready"
    logger = RunLogger(d, run.config, run.scene, start_time_ns=1_700_000_000_000_000_000,
                       background=True)  # fmt: skip
    logger.wait_ready()
    assert logger._remote._ready and logger._remote._proc.poll() is None
    assert (d / "log.mcap").exists()  # begun by the child before it said ready
    logger.wait_ready()  # once is enough: the second returns at once
    log_run(logger, run)  # and its final answer still reads as a success
    assert (d / "log.mcap").read_bytes() == (logged / "log.mcap").read_bytes()


# --- the ticker: a fixed field order, values packed at the call (csa run) ------------
def _plain(v):
    """A value as csa run passes it: Python numbers, tuples and lists."""
    return v.tolist() if hasattr(v, "tolist") else v


@pytest.mark.parametrize("background", [False, True])
def test_ticker_writes_the_same_mcap_as_tick(tmp_path, run, logged, background):
    names = tuple(next(tick_records(run))[1])
    d = tmp_path / "ticker"
    logger = RunLogger(
        d, run.config, run.scene, start_time_ns=1_700_000_000_000_000_000, background=background
    )
    tick = logger.ticker(names)
    for t, rec in tick_records(run):
        values = rec.values()
        tick(t, *(map(_plain, values) if background else values))  # numpy or plain: same
        if t == 1.2:
            logger.event(t, "gripper", {"open": True})
    logger.close(run.summary)
    assert (d / "log.mcap").read_bytes() == (logged / "log.mcap").read_bytes()


def test_ticker_with_some_fields_links_on_pose_ticks_and_a_block_cut_at_the_end(tmp_path, run):
    """Fields left out are defaults; links only where the pose channel samples; the last
    tick cuts a block (close then writes an empty final block), as with tick."""
    names = ("links", "force_measured", "segment_name", "mode", "input_stale")
    recs = list(tick_records(run))[:2002]  # the block cut at t = 2.001 s is the last tick
    last_k = None
    rows = []
    for t, rec in recs:
        k = int(np.floor(t * S.POSE_RATE_HZ + 1e-9))
        links = rec["links"] if k != last_k else None
        last_k = k
        rows.append((t, dict(zip(names, (links, *(rec[n] for n in names[1:])), strict=True))))
    files = []
    for how in ("tick", "inline", "background"):
        d = tmp_path / how
        lg = RunLogger(d, run.config, run.scene, formats=("mcap",), start_time_ns=7,
                       background=how == "background")  # fmt: skip
        tick = lg.ticker(names) if how != "tick" else None
        for t, rec in rows:
            if tick is None:
                lg.tick(t, rec)
            else:
                tick(t, *rec.values())
        lg.close({})
        files.append((d / "log.mcap").read_bytes())
    assert files[0] == files[1] == files[2]
    data = read_mcap(tmp_path / "background" / "log.mcap")
    assert data.n_ticks == 2002 and np.all(np.isnan(data.ticks["rate"]))
    np.testing.assert_array_equal(data.ticks["input_stale"], run.ticks["input_stale"][:2002])
    np.testing.assert_array_equal(data.ticks["force_measured"], run.ticks["force_measured"][:2002])
    assert [s["segment_name"] for s in data.segments] == ["approach", "polish"]


@pytest.mark.parametrize("background", [False, True])
def test_ticker_rejects_bad_values_at_the_call(tmp_path, run, background):
    lg = RunLogger(tmp_path / "e", run.config, formats=("mcap",), background=background)
    with pytest.raises(ValueError, match="unknown tick field"):
        lg.ticker(("forse_measured",))
    with pytest.raises(ValueError, match="twice"):
        lg.ticker(("rate", "rate"))
    tick = lg.ticker(("input", "mode", "rate", "segment", "links"))
    with pytest.raises(ValueError, match=r"input: expected shape \(3,\)"):
        tick(0.0, (1.0, 2.0), "free", 1.0, 0, None)
    with pytest.raises(ValueError, match="mode: expected one of"):
        tick(0.0, (0.0, 0.0, 0.0), "flying", 1.0, 0, None)
    with pytest.raises(ValueError, match="rate: expected float"):
        tick(0.0, (0.0, 0.0, 0.0), "free", "fast", 0, None)
    with pytest.raises(ValueError, match="segment: expected integer"):
        tick(0.0, (0.0, 0.0, 0.0), "free", 1.0, 1.5, None)
    with pytest.raises(ValueError, match=r"links: expected \(n_links, 7\)"):
        tick(0.0, (0.0, 0.0, 0.0), "free", 1.0, 0, np.zeros((9, 6)))
    with pytest.raises(TypeError):
        tick(0.0, (0.0, 0.0, 0.0), "free")  # a value missing
    tick(0.0, (0.0, 0.5, 0.0), "surface", 0.5, 2, None)  # the logger still works
    with pytest.raises(ValueError, match="ticker"):
        lg.tick(0.001, rate=1.0)  # one source of ticks per logger
    with pytest.raises(ValueError, match="ticker"):
        lg.ticker(("rate",))
    lg.close({})
    data = read_mcap(tmp_path / "e" / "log.mcap")
    assert data.n_ticks == 1 and data.ticks["mode"][0] == 1 and data.ticks["segment"][0] == 2
    assert data.ticks["rate"][0] == 0.5 and list(data.ticks["input"][0]) == [0.0, 0.5, 0.0]
    lg2 = RunLogger(tmp_path / "f", run.config, formats=("mcap",))
    lg2.tick(0.0, rate=1.0)
    with pytest.raises(ValueError, match="ticker"):
        lg2.ticker(("rate",))
    lg2.close({})


def test_background_writer_imports_this_csa_cli_not_the_working_directorys(
    tmp_path, run, monkeypatch
):
    """The child runs this installation's writer whatever the run's working directory."""
    other = tmp_path / "elsewhere"
    (other / "csa_cli" / "logs").mkdir(parents=True)
    (other / "csa_cli" / "__init__.py").write_text("raise ImportError('the wrong csa_cli')\n")
    monkeypatch.chdir(other)
    lg = RunLogger("r", run.config, run.scene, formats=("mcap",), background=True)
    for t, rec in list(tick_records(run))[:300]:
        lg.tick(t, rec)
    lg.close({})
    assert read_mcap(other / "r" / "log.mcap").n_ticks == 300


@pytest.mark.skipif(not os.path.exists("/proc/self/environ"), reason="needs /proc")
def test_background_writer_runs_without_blas_thread_pools(tmp_path, run, monkeypatch):
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "4")
    lg = RunLogger(tmp_path / "b", run.config, formats=("mcap",), background=True)
    try:
        env = open(f"/proc/{lg._remote._proc.pid}/environ", "rb").read().split(b"\0")
    finally:
        lg.close({})
    assert b"OPENBLAS_NUM_THREADS=1" in env and b"OMP_NUM_THREADS=1" in env
