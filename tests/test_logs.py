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
    fast = decode_block(b"".join(old))  # the earlier writer's fixed layout, known
    assert fast is not None and list(fast) == list(decode_block(data))
    for back in (fast, decode_generic(old)):
        assert np.isnan(back["tau"]).all() and back["tau"].shape == (20, 7)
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


def _frame_transforms(sec: int, nsec: int, frames: list) -> bytes:
    """The tests' reference /tf encoding, one frame at a time: a ``foxglove.FrameTransforms``
    message (protobuf) with, for each ``(child, pose)`` or ``(parent, child, pose)`` of
    ``frames`` (pose: x, y, z, qx, qy, qz, qw), a FrameTransform from ``parent`` (default
    ``world``) stamped ``sec``, ``nsec``, every double written (mcap_write.tf_messages
    builds the same bytes for a block at once)."""
    from csa_cli.logs.mcap_write import _TF_POSE
    from csa_cli.logs.tickcodec import varint

    inner = b"\x08" + varint(sec) + b"\x10" + varint(nsec)  # Timestamp seconds, nanos
    head = b"\x0a" + bytes((len(inner),)) + inner  # len(inner) <= 17
    out = []
    for frame in frames:
        parent, child, p = frame if len(frame) == 3 else ("world", *frame)
        up, raw = parent.encode(), child.encode()
        name = b"\x12" + varint(len(up)) + up + b"\x1a" + varint(len(raw)) + raw
        out += (b"\x0a" + varint(len(head) + _TF_POSE.size + len(name)), head, name, _TF_POSE.pack(
            0x22, 27, 0x09, p[0], 0x11, p[1], 0x19, p[2],
            0x2A, 36, 0x09, p[3], 0x11, p[4], 0x19, p[5], 0x21, p[6],
        ))  # fmt: skip
    return b"".join(out)


def test_tf_messages_decode_as_the_sdks_own():
    """/tf is encoded by hand (the reference _frame_transforms): a protobuf decoder reads the
    same FrameTransforms as from the SDK's encoding of the same values (bar -0.0, which the
    SDK leaves out as a default, so it reads back as +0.0; written here, it keeps its sign)."""
    from foxglove import messages as fm
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    from csa_cli.logs.mcap_write import _tf_schema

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


def test_tf_messages_of_a_block_are_the_per_frame_encoding():
    """mcap_write.tf_messages builds a block's /tf messages with numpy: each must be the
    bytes _frame_transforms makes of that sample's frames (links as far as there are
    names, then the tool, commanded and nominal points where finite, with the tool's
    orientation or identity), across second boundaries and stamps of every length."""
    from csa_cli.logs.logger import Block
    from csa_cli.logs.mcap_write import tf_messages

    rng = np.random.default_rng(7)
    n = 400
    t = np.sort(rng.uniform(0.0, 3.0, n))
    t[:3] = [0.0, 1e-9, 0.999_999_999]
    cols = {"t": t}
    for key in ("tool_position", "commanded_position", "nominal_position"):
        cols[key] = rng.normal(size=(n, 3))
        cols[key][rng.random(n) < 0.2, rng.integers(0, 3)] = np.nan
    quat = rng.normal(size=(n, 4))
    quat[rng.random(n) < 0.1] = 0.0
    quat[rng.random(n) < 0.1, 2] = np.inf
    cols["tool_orientation"] = quat
    pose_idx = np.unique(rng.integers(0, n, 150))
    names = tuple(f"panda_link{i}" for i in range(5))
    links = []
    for _ in pose_idx:
        k = int(rng.integers(0, 8))  # none, fewer than the names, as many, more
        links.append(None if k == 0 else rng.normal(size=(k, 7)))
    empty = np.zeros(0, dtype=np.int64)
    start_ns = 1_700_000_000_123_456_789
    for lk in (links, None):
        blk = Block(cols, lk, pose_idx, empty, empty, [], [])
        got = tf_messages(start_ns, names, blk)
        assert len(got) == len(pose_idx)
        for j, i in enumerate(pose_idx.tolist()):
            q = quat[i] if np.all(np.isfinite(quat[i])) and np.any(quat[i]) else [0, 0, 0, 1.0]
            frames = []
            if lk is not None and lk[j] is not None:
                frames += [(nm, pose.tolist()) for nm, pose in zip(names, lk[j], strict=False)]
            for name, key in (("tool", "tool_position"), ("tool_commanded", "commanded_position"),
                              ("tool_nominal", "nominal_position")):  # fmt: skip
                if np.all(np.isfinite(cols[key][i])):
                    frames.append((name, [*cols[key][i].tolist(), *np.asarray(q, float).tolist()]))
            ns = start_ns + int(round(float(t[i]) * 1e9))
            want = _frame_transforms(ns // 10**9, ns % 10**9, frames) if frames else None
            assert got[j] == want, (j, i)
    assert tf_messages(start_ns, names, Block(cols, None, empty, empty, empty, [], [])) == []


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
        tail = [blk.path_tail[1]] if blk.path_tail is not None else []
        for pts in blk.path_points + tail:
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
    np.testing.assert_array_equal(got, np.round(long.ticks["t"] * 1e9).astype(np.int64))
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
    # (and the paths' end, at the last tick, after the last batch: an export's final
    # block has no ticks)
    assert len(pieces) == chunks["/plots/input"] + 1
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
    assert sorted(p.name for p in d.iterdir()) == ["foxglove-layout.json", "log.mcap", "log.rrd"]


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


# --- the 3-D channels decoded, the RRD's values and blueprint, --rerun spawn ----------
START_NS = 1_700_000_000_000_000_000  # the start_time_ns of the `logged` fixture


def decoded(path, topic):
    """``(log time - START_NS, message)`` of each message on ``topic``, decoded with
    mcap-protobuf-support (the Foxglove schemas the file carries), in log-time order."""
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        msgs = reader.iter_decoded_messages(topics=[topic], log_time_order=True)
        return [(m.log_time - START_NS, msg) for _s, _c, m, msg in msgs]


def stamp_ns(ts):
    return ts.seconds * 1_000_000_000 + ts.nanos


def xyz(v):
    return [v.x, v.y, v.z]


def xyzw(q):
    return [q.x, q.y, q.z, q.w]


def path_indices(n):
    """Ticks of a 1 kHz run kept in the path polylines: the 20 Hz samples (every 50th
    tick) and the run's last tick, which closes the path."""
    assert S.PATH_SAMPLE_HZ == 20.0
    return np.append(np.arange(0, n, 50), n - 1)


def mcap_path_pieces(path):
    """``{"nominal": [...], "executed": [...]}``: the points (n, 3) of each piece of each
    path on /scene/path, in order; checks what every piece and message must be."""
    pieces = {"nominal": [], "executed": []}
    last_k = -1
    for ns, msg in decoded(path, S.TOPIC_PATH):
        ks = set()
        for ent in msg.entities:
            name, k = ent.id.split("/")
            ks.add(int(k))
            assert ent.frame_id == S.WORLD_FRAME
            assert stamp_ns(ent.timestamp) == START_NS + ns
            (line,) = ent.lines
            assert line.type == 0  # LINE_STRIP
            pieces[name].append(np.array([xyz(p) for p in line.points]))
        assert len(ks) == 1 and min(ks) > last_k, [e.id for e in msg.entities]
        last_k = min(ks)
    return pieces


def joined(pieces):
    """A path's pieces as one polyline; each piece starts at the last one's end."""
    for a, b in itertools.pairwise(pieces):
        np.testing.assert_array_equal(b[0], a[-1])
    return np.concatenate([pieces[0]] + [p[1:] for p in pieces[1:]])


def test_mcap_scene_path_is_the_runs_nominal_and_executed_path(logged, run):
    """/scene/path: at 2 Hz (and at the last tick) one LineStrip piece of each path,
    together the run's nominal and measured tool points at 20 Hz, exactly."""
    t = run.ticks["t"]
    n = len(t)
    times = [ns for ns, _m in decoded(logged / "log.mcap", S.TOPIC_PATH)]
    # the piece at t = 0 holds one point (no line, so no message); then every 0.5 s
    assert S.PATH_RATE_HZ == 2.0
    assert times == [500_000_000 * k for k in range(1, 6)] + [int(round(t[-1] * 1e9))]
    pieces = mcap_path_pieces(logged / "log.mcap")
    idx = path_indices(n)
    for name, col in (("nominal", "nominal_position"), ("executed", "tool_position")):
        assert len(pieces[name]) == 6, name
        got = joined(pieces[name])
        want = np.asarray(run.ticks[col])[idx]
        assert len(got) == len(want), name
        np.testing.assert_array_equal(got, want, err_msg=name)
        np.testing.assert_array_equal(got[-1], run.ticks[col][-1])  # closed at the end
    # the two paths are not the same points (a swap would show)
    assert not np.array_equal(joined(pieces["nominal"]), joined(pieces["executed"]))


def test_mcap_scene_path_starts_at_the_runs_first_position(logged, run):
    pieces = mcap_path_pieces(logged / "log.mcap")
    for name, col in (("nominal", "nominal_position"), ("executed", "tool_position")):
        np.testing.assert_array_equal(pieces[name][0][0], run.ticks[col][0], err_msg=name)


def test_paths_end_at_the_last_tick_when_it_cuts_a_block(tmp_path, run):
    """701 ticks in 0.7 s blocks: the block cut at t = 0.700 s is the last tick."""
    from rerun.chunk import RrdReader

    d = tmp_path / "cut"
    lg = RunLogger(d, run.config, run.scene, block_s=0.7, start_time_ns=START_NS)
    for t, rec in itertools.islice(tick_records(run), 701):
        lg.tick(t, rec)
    lg.close({})
    last = run.ticks["tool_position"][700]
    np.testing.assert_array_equal(joined(mcap_path_pieces(d / "log.mcap")["executed"])[-1], last)
    rrd_path = joined(rrd_path_pieces(RrdReader(str(d / "log.rrd")), "executed"))
    np.testing.assert_array_equal(rrd_path[-1], last.astype(np.float32))


def test_mcap_scene_force_is_an_arrow_at_the_tool_of_5_mm_per_newton(logged, run):
    """/scene/force at 10 Hz: one arrow at the measured tool point along the measured
    force, FORCE_ARROW_SCALE (5 mm) per newton long."""
    from scipy.spatial.transform import Rotation

    from csa_cli.logs.mcap_write import FORCE_ARROW_SCALE

    assert S.FORCE_ARROW_RATE_HZ == 10.0 and FORCE_ARROW_SCALE == 0.005
    msgs = decoded(logged / "log.mcap", S.TOPIC_FORCE)
    idx = np.arange(0, len(run.ticks["t"]), 100)  # 10 Hz of a 1 kHz run
    assert [ns for ns, _m in msgs] == [100_000_000 * k for k in range(len(idx))]
    with_force = 0
    for (ns, msg), i in zip(msgs, idx.tolist(), strict=True):
        (ent,) = msg.entities
        assert ent.id == "force" and ent.frame_id == S.WORLD_FRAME
        assert stamp_ns(ent.timestamp) == START_NS + ns
        (arrow,) = ent.arrows
        assert xyz(arrow.pose.position) == run.ticks["tool_position"][i].tolist()
        force = run.ticks["wrench"][i, :3]
        mag = float(np.linalg.norm(force))
        length = arrow.shaft_length + arrow.head_length
        assert length == pytest.approx(FORCE_ARROW_SCALE * mag, rel=1e-12, abs=1e-4), i
        if mag > 0:
            with_force += 1
            along = Rotation.from_quat(xyzw(arrow.pose.orientation)).apply([1.0, 0.0, 0.0])
            np.testing.assert_allclose(along, force / mag, rtol=0, atol=1e-12)
    assert 0 < with_force < len(idx)  # both segments: free (no force), surface (~10 N)


def test_mcap_tf_has_the_tool_commanded_and_nominal_frames_at_the_pose_rate(logged, run):
    """/tf at 50 Hz: frames tool, tool_commanded, tool_nominal from world at the run's
    tool_position, commanded_position, nominal_position (the measured orientation)."""
    assert S.POSE_RATE_HZ == 50.0
    msgs = decoded(logged / "log.mcap", S.TOPIC_TF)
    idx = np.arange(0, len(run.ticks["t"]), 20)  # 50 Hz of a 1 kHz run
    assert [ns for ns, _m in msgs] == [20_000_000 * k for k in range(len(idx))]
    differ = 0
    for (ns, msg), i in zip(msgs, idx.tolist(), strict=True):
        frames = {tf.child_frame_id: tf for tf in msg.transforms}
        assert len(frames) == len(msg.transforms) == len(LINK_NAMES) + 3
        for frame, col in (
            (S.TOOL_FRAME, "tool_position"),
            ("tool_commanded", "commanded_position"),
            ("tool_nominal", "nominal_position"),
        ):
            tf = frames[frame]
            assert tf.parent_frame_id == S.WORLD_FRAME
            assert stamp_ns(tf.timestamp) == START_NS + ns
            assert xyz(tf.translation) == run.ticks[col][i].tolist(), (frame, i)
            assert xyzw(tf.rotation) == run.ticks["tool_orientation"][i].tolist()
        differ += xyz(frames["tool_commanded"].translation) != xyz(
            frames["tool_nominal"].translation
        )
    assert differ > 0  # the correction window: the two frames would show a swap


def rrd_path_pieces(reader, name):
    """The pieces of ``world/path/NAME/k`` in an RRD, in the order of k, each (n, 3)."""
    pieces = {}
    for chunk in reader.stream():
        if chunk.entity_path.startswith(f"/world/path/{name}/"):
            batch = chunk.to_record_batch()
            col = [c for c in batch.schema.names if c.endswith(":strips")][0]
            (strips,) = batch.column(col).to_pylist()
            (strip,) = strips
            pieces[int(chunk.entity_path.rsplit("/", 1)[1])] = np.array(strip)
    return [pieces[k] for k in sorted(pieces)]


def test_rrd_nominal_and_commanded_plots_and_the_paths_are_the_runs_values(logged, run):
    from rerun.chunk import RrdReader

    reader = RrdReader(str(logged / "log.rrd"))
    series = {"/plots/nominal": [], "/plots/commanded": []}
    for chunk in reader.stream():
        if chunk.entity_path in series and not chunk.is_static:
            batch = chunk.to_record_batch()
            col = [c for c in batch.schema.names if c.endswith(":scalars")][0]
            ns = batch.column("time").to_numpy().astype("timedelta64[ns]").astype(np.int64)
            series[chunk.entity_path] += zip(ns.tolist(), batch.column(col).to_pylist(),
                                             strict=True)  # fmt: skip
    t_ns = np.round(run.ticks["t"] * 1e9).astype(np.int64)  # (csa's whole nanoseconds)
    for entity, col in (("/plots/nominal", "nominal"), ("/plots/commanded", "commanded")):
        rows = sorted(series[entity], key=lambda tv: tv[0])
        np.testing.assert_array_equal([tv[0] for tv in rows], t_ns, err_msg=entity)
        np.testing.assert_array_equal(np.array([tv[1] for tv in rows]), run.ticks[col],
                                      err_msg=entity)  # fmt: skip
    # the paths: the 20 Hz samples from the first tick to the last, as float32
    idx = path_indices(len(run.ticks["t"]))
    for name, col in (("nominal", "nominal_position"), ("executed", "tool_position")):
        pieces = rrd_path_pieces(reader, name)
        assert pieces, name
        want = np.asarray(run.ticks[col])[idx].astype(np.float32)
        np.testing.assert_array_equal(joined(pieces), want, err_msg=name)


def blueprint_layout(reader):
    """The blueprint store of an RRD as a tree: a container is ``(kind, [children])``
    (kind: Tabs, Horizontal, Vertical, Grid), a view ``(class, origin)``."""
    import uuid

    import rerun.blueprint as rrb

    (store,) = reader.blueprints()
    rows = {}
    for chunk in reader.stream(store=store):
        batch = chunk.to_record_batch()
        for c in batch.schema.names:
            if ":" in c:
                (value,) = batch.column(c).to_pylist()
                rows.setdefault(chunk.entity_path.lstrip("/"), {})[c.split(":", 1)[1]] = value
    kinds = {k.value: k.name for k in rrb.components.ContainerKind}  # 1: Tabs, ...

    def node(path):
        r = rows[path]
        if path.startswith("container/"):
            (kind,) = r["container_kind"]
            return (kinds[kind], [node(p) for p in r["contents"]])
        ((cls,), (origin,)) = r["class_identifier"], r["space_origin"]
        return (cls, origin)

    (root,) = rows["viewport"]["root_container"]
    return store, node(f"container/{uuid.UUID(bytes=bytes(root))}")


def test_rrd_carries_the_blueprint_of_the_docs(logged):
    """The default blueprint is in log.rrd as its own store: the 3-D view of world on
    the left over events/config/summary tabs, the input, correction and force plots on
    the right over tabs of rate, phase, segment, flags, nominal, commanded."""
    from rerun.chunk import RrdReader

    reader = RrdReader(str(logged / "log.rrd"))
    store, layout = blueprint_layout(reader)
    assert store.application_id == "csa"
    plots = [("TimeSeries", f"plots/{p}") for p in ("input", "correction", "force")]
    tabs = ["rate", "phase", "segment", "flags", "nominal", "commanded"]
    assert layout == (
        "Horizontal",
        [
            (
                "Vertical",
                [
                    ("3D", "world"),
                    (
                        "Tabs",
                        [
                            ("TextLog", "events"),
                            ("TextDocument", "config"),
                            ("TextDocument", "summary"),
                        ],
                    ),  # fmt: skip
                ],
            ),
            ("Vertical", [*plots, ("Tabs", [("TimeSeries", f"plots/{p}") for p in tabs])]),
        ],
    )
    # every view's origin has data in the recording
    entities = {chunk.entity_path.lstrip("/") for chunk in reader.stream()}

    def origins(n):
        return [o for c in n[1] for o in origins(c)] if isinstance(n[1], list) else [n[1]]

    for origin in origins(layout):
        assert any(e == origin or e.startswith(origin + "/") for e in entities), origin


def no_rerun_on_path(monkeypatch):
    """PATH without the directories that hold a ``rerun`` executable (the venv has one)."""
    import shutil

    dirs = os.environ.get("PATH", "").split(os.pathsep)
    keep = [p for p in dirs if not os.path.exists(os.path.join(p, "rerun"))]
    monkeypatch.setenv("PATH", os.pathsep.join(keep))
    assert shutil.which("rerun") is None


NO_VIEWER = "--rerun: no Rerun viewer ('rerun') found on PATH"


@pytest.mark.parametrize("background", [False, True])
def test_rerun_spawn_without_a_viewer_is_a_csa_error(
    tmp_path, run, monkeypatch, background, started_writers
):
    """Nothing is spawned and, in the background, no writer process is started."""
    import rerun as rr

    no_rerun_on_path(monkeypatch)
    spawned, started = [], started_writers
    monkeypatch.setattr(rr, "spawn", lambda *a, **k: spawned.append(a))
    with pytest.raises(CsaError) as err:
        RunLogger(tmp_path / "s", run.config, run.scene, rerun_live="spawn",
                  background=background)  # fmt: skip
    assert str(err.value) == NO_VIEWER
    assert spawned == [] and started == []
    assert not (tmp_path / "s" / "log.rrd").exists()


@pytest.fixture(scope="module")
def rivets(tmp_path_factory):
    """A bundled model (rivets) and a trace of no input, for short ``csa run``s."""
    from csa_cli.learn import learn_task

    d = tmp_path_factory.mktemp("rivets")
    learn_task(os.path.join(ROOT, "tasks", "rivets.yaml"), d / "rivets.model")
    (d / "zero.csv").write_text("# format: csa.trace/1\nt,ax,ay,az,buttons\n0.0,0.0,0.0,0.0,0\n")
    return d / "rivets.model", d / "zero.csv"


def test_csa_run_rerun_spawn_without_a_viewer_exits_2_with_one_error_line(
    tmp_path, monkeypatch, capfd, rivets, started_writers
):
    """In process: exit 2, one ``error:`` line, no traceback; the log writer started
    before the model was loaded is ended, and no log is left."""
    import csa_cli.sim  # noqa: F401 - pybullet's banner, printed here under capfd, not below
    from csa_cli.cli import main

    model, trace = rivets
    started = started_writers
    no_rerun_on_path(monkeypatch)
    capfd.readouterr()
    out = tmp_path / "r"
    rc = main(["run", str(model), "--trace", str(trace), "--until", "0.5",
               "--rerun", "spawn", "-o", str(out)])  # fmt: skip
    stdout, stderr = capfd.readouterr()
    assert rc == 2, stderr
    lines = [ln for ln in stderr.splitlines() if ln.strip() and not ln.startswith("warning:")]
    assert lines == [f"error: {NO_VIEWER}"], stderr
    assert "Traceback" not in stderr + stdout
    assert len(started) == 1 and started[0]._proc.poll() is not None
    assert not (out / "log.mcap").exists() and not (out / "log.rrd").exists()


@pytest.mark.parametrize("where", ["process", "inline"])
@pytest.mark.parametrize("url", ["rerun+http:///proxy", "rerun+http://:9876/proxy",
                                 "rerun+http://h:1"])  # fmt: skip
def test_csa_run_rerun_to_a_url_rerun_cannot_use_exits_2_with_one_error_line(
    tmp_path, capfd, rivets, where, url
):
    """A URL rerun's own parser refuses (no host, no path): exit 2 and one ``error:``
    line naming --rerun and rerun's reason, with either log writer; no log is left (the
    rrd writer, which reads --rerun, opens first). Without the check, a URL with no
    host passed as a viewer not reached, and rerun raised a RuntimeError on the others."""
    import csa_cli.sim  # noqa: F401 - pybullet's banner, printed here under capfd, not below
    from csa_cli.cli import main

    model, trace = rivets
    capfd.readouterr()
    out = tmp_path / "r"
    rc = main(["run", str(model), "--trace", str(trace), "--until", "0.2", "--rerun", url,
               "--log-writer", where, "-o", str(out)])  # fmt: skip
    stdout, stderr = capfd.readouterr()
    assert rc == 2, stderr
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: --rerun: "), stderr
    # (the writer process's error says it is the log writer's)
    assert f'not a URL rerun can connect to: invalid endpoint "{url}"' in lines[0], stderr
    assert "Traceback" not in stderr + stdout
    assert not (out / "log.mcap").exists() and not (out / "log.rrd").exists()


def test_csa_run_rerun_spawn_without_a_viewer_in_a_real_process(tmp_path, rivets):
    """``python -m csa_cli.cli run ... --rerun spawn`` with no viewer on PATH: exit 2
    and stderr exactly the one error line (stdout empty)."""
    model, trace = rivets
    dirs = os.environ.get("PATH", "").split(os.pathsep)
    path = os.pathsep.join(p for p in dirs if not os.path.exists(os.path.join(p, "rerun")))
    proc = subprocess.run(
        [sys.executable, "-m", "csa_cli.cli", "run", str(model), "--trace", str(trace),
         "--until", "0.5", "--rerun", "spawn", "-o", str(tmp_path / "r")],
        capture_output=True, text=True, check=False, timeout=300, cwd=ROOT,
        env={**os.environ, "PATH": path},
    )  # fmt: skip
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr == f"error: {NO_VIEWER}\n"
    assert proc.stdout == ""


def _rrd_rows(path) -> Counter:
    from rerun.chunk import RrdReader

    rows: Counter = Counter()
    for chunk in RrdReader(str(path)).stream():
        rows[(chunk.entity_path, chunk.is_static)] += chunk.num_rows
    return rows


@pytest.mark.slow
@pytest.mark.parametrize("where", ["process", "inline"])
def test_csa_run_rerun_to_a_viewer_that_is_not_there_warns_and_writes_the_rrd_in_full(
    tmp_path, rivets, where
):
    """``--rerun URL`` with nothing listening there: the run completes (exit 0), one
    warning line says the viewer was not reached, and log.rrd holds every row the same
    run writes without --rerun. (It used to end in a traceback inline and in ``error:
    log writer: log writer: RuntimeError ...`` and status crashed with a writer process;
    then it waited out rerun's retries, about 20 s, before it said so.)"""
    import socket

    model, trace = rivets
    with socket.socket() as sock:  # a port nothing listens on
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    url = f"rerun+http://127.0.0.1:{port}/proxy"
    outs = {}
    for live in (None, url):
        out = tmp_path / ("live" if live else "file") / "r"
        args = ["--rerun", live] if live else []
        proc = subprocess.run(
            [sys.executable, "-m", "csa_cli.cli", "run", str(model), "--trace", str(trace),
             "--until", "0.5", "--log-writer", where, "-o", str(out), *args],
            capture_output=True, text=True, check=False, timeout=300, cwd=ROOT,
        )  # fmt: skip
        assert proc.returncode == 0, proc.stderr
        assert "Traceback" not in proc.stderr
        outs[live] = (out, proc.stderr)
    out, err = outs[url]
    ours = [ln for ln in err.splitlines() if ln.startswith(("warning:", "error:"))]
    assert len(ours) == 1, err
    assert ours[0].startswith(f"warning: --rerun {url}: the viewer was not reached ("), err
    assert f"(nothing accepts a connection at 127.0.0.1:{port}: " in ours[0], err
    assert ours[0].endswith(f"); the run is logged to {out / 'log.rrd'} alone"), err
    assert json.loads((out / "summary.json").read_text())["status"] == "cut"  # (--until)
    assert _rrd_rows(out / "log.rrd") == _rrd_rows(outs[None][0] / "log.rrd")


@pytest.mark.slow
def test_rerun_spawn_spawns_for_this_recording(tmp_path, monkeypatch, capfd):
    """rr.spawn is given the writer's own recording: without it, spawn looks for a
    global recording (csa makes none) and does nothing, and the run then waited for
    ever for a viewer at close. A viewer that accepted at the start and is gone at the
    end gets LIVE_FLUSH_S, then one warning line."""
    import socket

    import rerun as rr

    from csa_cli.logs import rrd
    from csa_cli.logs import viewer as live_viewer

    calls = []
    monkeypatch.setattr(rrd, "viewer_binary", lambda: "/usr/bin/rerun")
    monkeypatch.setattr(rr, "spawn", lambda **kw: calls.append(kw))
    monkeypatch.setattr(rrd, "LIVE_FLUSH_S", 1.0)
    with socket.socket() as viewer:  # a port that accepts, standing in for the viewer's
        viewer.bind(("127.0.0.1", 0))
        viewer.listen()
        monkeypatch.setattr(live_viewer, "VIEWER_PORT", viewer.getsockname()[1])
        w = rrd.RrdLogWriter(tmp_path / "log.rrd", "rec-1", live="spawn")
    assert calls == [{"connect": False, "recording": w.rec}]
    assert w.live == "spawn"  # it accepted: the stream goes to it
    w.abort()  # the "viewer" is gone (and never spoke rerun): a warning, the file closed
    err = capfd.readouterr().err.splitlines()
    ours = [ln for ln in err if ln.startswith("warning:")]
    assert len(ours) == 1 and ours[0].startswith("warning: --rerun spawn: the viewer was not "
                                                 "reached ("), err  # fmt: skip
    assert ours[0].endswith(f"); {tmp_path / 'log.rrd'} is written in full"), err
    assert (tmp_path / "log.rrd").stat().st_size > 0


def test_a_live_viewer_that_is_not_there_is_said_at_once_and_the_file_written_alone(
    tmp_path, capfd
):
    """Nothing accepts a connection at the viewer's address when the writer opens: one
    warning line then, and the file alone (no gRPC sink that retries for seconds at
    the start and at the end); the file is complete."""
    import socket

    from csa_cli.logs import rrd
    from csa_cli.logs import viewer as live_viewer

    with socket.socket() as sock:  # a port nothing listens on
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    assert live_viewer.viewer_address(f"rerun+http://127.0.0.1:{port}/proxy") == (
        "127.0.0.1", port)  # fmt: skip
    named = live_viewer.viewer_address("rerun+https://viewer.example/proxy")
    assert named == ("viewer.example", live_viewer.VIEWER_PORT)
    url = f"rerun+http://127.0.0.1:{port}/proxy"
    w = rrd.RrdLogWriter(tmp_path / "log.rrd", "rec-1", live=url)
    assert w.live is None and w.batch_s == rrd.BATCH_S  # written as a file alone
    w.abort()
    err = capfd.readouterr().err.splitlines()
    assert err == [f"warning: --rerun {url}: the viewer was not reached (nothing accepts a "
                   f"connection at 127.0.0.1:{port}: Connection refused); the run is logged "
                   f"to {tmp_path / 'log.rrd'} alone"]  # fmt: skip
    assert (tmp_path / "log.rrd").stat().st_size > 0


def test_a_log_written_before_tau_reads_fast_with_tau_nan():
    """tests/golden/log_before_tau.mcap: synthetic_run(0.2, seed=3) logged by csa as of
    commit a6165c5, before ``tau`` (csa.Tick field 41) was added: read through the
    earlier writer's fixed layout (not the generic decoder), every field as it was
    written, tau NaN."""
    from csa_cli.logs import tickcodec

    calls = []
    generic = tickcodec.decode_generic
    data = None
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr("csa_cli.logs.mcap_read.decode_generic", lambda m: calls.append(1) or generic(m))
        data = read_mcap(os.path.join(ROOT, "tests", "golden", "log_before_tau.mcap"))
    assert not calls and data.complete and data.n_ticks == 200
    assert np.isnan(data.ticks["tau"]).all() and data.ticks["tau"].shape == (200, 7)
    run = synthetic_run(0.2, seed=3)
    for name in NUMERIC:
        if name != "tau":
            np.testing.assert_array_equal(data.ticks[name], expected_column(run, name), name)


def _fuzzed_rerun_urls(n: int, seed: int) -> list[str]:
    """``n`` --rerun values drawn with ``seed``: rerun+http(s):// with hosts that resolve
    without a network (or none), ports in and out of range or not numbers, paths or
    none, and stray characters."""
    rng = np.random.default_rng(seed)
    hosts = ["127.0.0.1", "[::1]", "localhost", "127.0.0.1", "[::1]", "localhost",  # usable
             "", " ", "a b", "127.0.0.1.", "[::1", "%00", "\u202e",
             "127.0.0.1@127.0.0.1"]  # fmt: skip
    ports = ["", ":", ":1", ":9876", ":65535", "", ":1", ":9876",  # (half of them usable)
             ":0", ":65536", ":99999", ":-1", ":x", ":9 9", ":1e3", ":+1"]  # fmt: skip
    paths = ["/proxy", "/proxy", "/proxy", "/relay", "", "/", "/proxy?x=1", "/%ff", "#frag",
             "/" + "p" * 300]  # fmt: skip
    urls = []
    for _ in range(n):
        scheme = ("rerun+http://", "rerun+https://")[int(rng.integers(2))]
        urls.append(scheme + str(rng.choice(hosts)) + str(rng.choice(ports))
                    + str(rng.choice(paths)))  # fmt: skip
    return urls


def test_fuzzed_rerun_urls_are_refused_or_logged_to_the_file_never_a_traceback(tmp_path, capfd):
    """Every fuzzed --rerun URL (seeded) is refused by the options or by the writer with
    one CsaError naming --rerun, or the writer opens, warns once that the viewer was not
    reached (nothing listens at these addresses) and writes its file alone; nothing
    else is raised."""
    from csa_cli.errors import CsaError
    from csa_cli.logs import rrd
    from csa_cli.loop.options import RunOptions, check_options

    kinds = Counter()
    for k, url in enumerate(_fuzzed_rerun_urls(80, seed=26)):
        try:
            check_options(RunOptions(trace="t.csv", rerun=url))
            w = rrd.RrdLogWriter(tmp_path / f"{k}.rrd", f"rec-{k}", live=url)
        except CsaError as exc:
            assert exc.source == "--rerun" and len(exc.message) <= 300, (url, exc)
            kinds["refused"] += 1
            continue
        assert w.live is None, url  # nothing listens there
        w.abort()
        err = [ln for ln in capfd.readouterr().err.splitlines() if ln.startswith("warning:")]
        assert len(err) == 1 and "the viewer was not reached" in err[0], (url, err)
        kinds["file alone"] += 1
    assert kinds["refused"] >= 3 and kinds["file alone"] >= 3, kinds  # (both ways taken)
