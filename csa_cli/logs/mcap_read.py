"""Read ``log.mcap`` back: ``check_mcap`` (integrity) and ``read_mcap`` (a RunData).

The only module that imports ``mcap``. The file is read whole and walked record by
record (``mcap``'s record classes parse the top-level records, as
``StreamReader(validate_crcs=True)`` would, and the data section CRC is checked the same
way); chunks are decompressed and CRC-checked here and their records parsed with
``struct`` (much faster than one Python object per message), so a reader keeps every
message up to the first damaged or missing byte: a truncated or killed run reads up to
its last complete chunk.
"""

from __future__ import annotations

import json
import struct
import zlib
from collections import defaultdict
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path

import numpy as np
from mcap import records as R
from mcap.data_stream import ReadDataStream
from mcap.exceptions import EndOfFile, McapError, RecordLengthLimitExceeded
from mcap.opcode import Opcode
from mcap.stream_reader import CRCValidationError
from numpy.lib.stride_tricks import sliding_window_view

from ..errors import FormatError
from . import schema as S
from .tickcodec import LAYOUT_SIZES, SCHEMA_NAME, decode_block, decode_generic

_MSG_HEAD = struct.Struct("<HIQQ")
_REC_HEAD = struct.Struct("<BQ")
MAGIC = b"\x89MCAP0\r\n"
RECORD_SIZE_LIMIT = 4 * 2**30  # bytes, as mcap's StreamReader
_READERS = {
    Opcode.ATTACHMENT: R.Attachment.read,
    Opcode.ATTACHMENT_INDEX: R.AttachmentIndex.read,
    Opcode.CHANNEL: R.Channel.read,
    Opcode.CHUNK: R.Chunk.read,
    Opcode.CHUNK_INDEX: R.ChunkIndex.read,
    Opcode.DATA_END: R.DataEnd.read,
    Opcode.FOOTER: R.Footer.read,
    Opcode.HEADER: R.Header.read,
    Opcode.MESSAGE: R.Message.read,
    Opcode.METADATA: R.Metadata.read,
    Opcode.METADATA_INDEX: R.MetadataIndex.read,
    Opcode.SCHEMA: R.Schema.read,
    Opcode.STATISTICS: R.Statistics.read,
    Opcode.SUMMARY_OFFSET: R.SummaryOffset.read,
}


class ChannelMessages:
    """One channel's messages in file order, as (log time, payload) pairs.

    Kept as blocks, each the log times and the payloads' start and end offsets into the
    bytes they came in (a chunk's uncompressed data), so a chunk's 1000 ticks are not
    1000 Python objects until asked for: :meth:`rows` gives equal-sized payloads as one
    array.
    """

    def __init__(self) -> None:
        self.blocks: list[tuple[np.ndarray, np.ndarray, np.ndarray, bytes]] = []
        self._n = 0

    def add(self, times, starts, ends, data: bytes) -> None:
        """Append messages: log times (ns), payload offsets [start, end) into ``data``."""
        self.blocks.append(
            (
                np.asarray(times, dtype=np.uint64),
                np.asarray(starts, dtype=np.int64),
                np.asarray(ends, dtype=np.int64),
                data,
            )
        )
        self._n += len(self.blocks[-1][0])

    def __len__(self) -> int:
        return self._n

    def __iter__(self):
        for times, starts, ends, data in self.blocks:
            for t, a, b in zip(times.tolist(), starts.tolist(), ends.tolist(), strict=True):
                yield t, data[a:b]

    def log_times(self) -> np.ndarray:
        """Log times of every message, ns, array of uint64, shape (n,)."""
        return np.concatenate([b[0] for b in self.blocks] + [np.zeros(0, np.uint64)])

    def rows(self, size: int) -> np.ndarray | None:
        """Every payload as a row of an (n, size) uint8 array; None unless each payload is
        ``size`` bytes long."""
        parts = [np.zeros((0, size), np.uint8)]
        for _times, starts, ends, data in self.blocks:
            if not len(starts):
                continue
            if np.any(ends - starts != size):
                return None
            parts.append(sliding_window_view(np.frombuffer(data, np.uint8), size)[starts])
        return np.concatenate(parts)


@dataclass
class McapContents:
    """What a scan of an MCAP found."""

    schemas: dict[int, tuple[str, str, bytes]] = field(default_factory=dict)  # id: name, enc, data
    channels: dict[int, tuple[str, str, int]] = field(default_factory=dict)  # id: topic, enc, sid
    messages: dict[int, ChannelMessages] = field(
        default_factory=lambda: defaultdict(ChannelMessages)
    )
    problems: list[str] = field(default_factory=list)
    truncated: bool = False
    has_footer: bool = False
    has_data_end: bool = False
    statistics: R.Statistics | None = None
    n_chunks: int = 0
    n_chunk_indexes: int = 0
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)

    def topic_counts(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for cid, msgs in self.messages.items():
            topic = self.channels.get(cid, (f"<channel {cid}>",))[0]
            out[topic] = out.get(topic, 0) + len(msgs)
        return out

    def by_topic(self, topic: str) -> list[tuple[int, bytes]]:
        out: list[tuple[int, bytes]] = []
        for cid, (name, _enc, _sid) in self.channels.items():
            if name == topic:
                out.extend(self.messages.get(cid, []))
        return out


@dataclass
class McapCheck:
    """Result of :func:`check_mcap`: ``ok`` is True only for a complete, consistent file."""

    path: str
    ok: bool
    truncated: bool
    problems: list[str]
    n_messages: int
    n_chunks: int
    topics: dict[str, int]

    def __str__(self) -> str:
        state = "ok" if self.ok else ("truncated" if self.truncated else "invalid")
        lines = [f"{self.path}: {state}, {self.n_messages} messages in {self.n_chunks} chunks"]
        lines += [f"  problem: {p}" for p in self.problems]
        return "\n".join(lines)


def scan_mcap(path: str | Path) -> McapContents:
    """Read every record that can be read; note problems instead of raising (except for
    a file that is missing or not an MCAP at all)."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise FormatError(str(path), "file not found") from None
    except IsADirectoryError:
        raise FormatError(str(path), "is a directory, expected an MCAP file") from None
    magic = data[:8]
    if magic != MAGIC:
        what = "empty file" if not magic else "bad magic bytes"
        raise FormatError(str(path), f"not an MCAP file ({what})")
    out = McapContents()
    pos = len(MAGIC)
    while not out.has_footer:
        try:
            rec, end = _record_at(data, pos)
        except (McapError, struct.error, ValueError, EOFError, UnicodeDecodeError) as exc:
            out.truncated = True
            out.problems.append(f"unreadable after byte {pos}: {_describe(exc)}")
            break
        _take(out, rec)
        if out.truncated:
            break
        pos = end
    if out.has_footer and data[pos : pos + len(MAGIC)] != MAGIC:
        out.truncated = True
        out.problems.append(f"unreadable after byte {pos}: no closing magic bytes")
    if not out.has_footer and not out.truncated:
        out.truncated = True
        out.problems.append("no footer: the file ends early (killed or still being written)")
    _check_references(out)
    return out


def _record_at(data: bytes, pos: int):
    """The top-level record at byte ``pos`` (None for one csa does not use) and where
    the next one starts. Records are parsed by the ``mcap`` package's classes, except
    message indexes: csa never reads them, and parsing their entries one ``read8`` at a
    time cost more than the rest of a report. The data section CRC is checked when the
    data end record is reached, as ``StreamReader(validate_crcs=True)`` does."""
    if pos + _REC_HEAD.size > len(data):
        raise EndOfFile()
    op, length = _REC_HEAD.unpack_from(data, pos)
    if length > RECORD_SIZE_LIMIT:
        raise RecordLengthLimitExceeded(op, length, RECORD_SIZE_LIMIT)
    body, end = pos + _REC_HEAD.size, pos + _REC_HEAD.size + length
    if end > len(data):
        raise EndOfFile()
    if op == Opcode.MESSAGE_INDEX:
        _cid, n = struct.unpack_from("<HI", data, body)
        if n % 16 or 6 + n > length:
            raise ValueError(f"message index of {n} bytes in a record of {length}")
        return None, end
    read = _READERS.get(op)
    if read is None:
        return None, end
    stream = ReadDataStream(BytesIO(memoryview(data)[body:end]))
    rec = read(stream, length) if op == Opcode.MESSAGE else read(stream)
    if isinstance(rec, R.DataEnd) and rec.data_section_crc:
        crc = zlib.crc32(memoryview(data)[:pos])
        if crc != rec.data_section_crc:
            raise CRCValidationError(expected=rec.data_section_crc, actual=crc, record=rec)
    return rec, end


def _describe(exc: BaseException) -> str:
    name = type(exc).__name__
    text = str(exc)
    if name == "EndOfFile" or not text:
        return f"{name} (the file ends inside a record)"
    return f"{name}: {text[:120]}"


_Found = tuple[dict, dict, dict]  # schemas, channels, {channel: (log times, starts, ends)}


def _chunk(out: McapContents, rec: R.Chunk) -> None:
    """Decompress and check a chunk and parse its records; a damaged chunk keeps its
    records up to the damage and ends the scan."""
    try:
        data = _chunk_data(rec)
    except Exception as exc:  # noqa: BLE001 - zstd, lz4, CRC: all mean damaged
        _damaged(out, out.n_chunks + 1, exc)
        return
    out.n_chunks += 1
    found: _Found = ({}, {}, {})
    try:
        _parse_chunk(data, found)
    except Exception as exc:  # noqa: BLE001 - struct, bad lengths: all mean damaged
        _damaged(out, out.n_chunks, exc)
    schemas, channels, messages = found
    out.schemas.update(schemas)
    out.channels.update(channels)
    for cid, (times, starts, ends) in messages.items():
        out.messages[cid].add(times, starts, ends, data)


def _damaged(out: McapContents, number: int, exc: BaseException) -> None:
    out.truncated = True
    out.problems.append(f"chunk {number} is damaged ({_describe(exc)}); nothing after it was read")


def _take(out: McapContents, rec) -> None:
    if isinstance(rec, R.Chunk):
        _chunk(out, rec)
    elif isinstance(rec, R.Message):
        out.messages[rec.channel_id].add([rec.log_time], [0], [len(rec.data)], rec.data)
    elif isinstance(rec, R.Schema):
        out.schemas[rec.id] = (rec.name, rec.encoding, rec.data)
    elif isinstance(rec, R.Channel):
        out.channels[rec.id] = (rec.topic, rec.message_encoding, rec.schema_id)
    elif isinstance(rec, R.Statistics):
        out.statistics = rec
    elif isinstance(rec, R.ChunkIndex):
        out.n_chunk_indexes += 1
    elif isinstance(rec, R.Metadata):
        out.metadata[rec.name] = dict(rec.metadata)
    elif isinstance(rec, R.DataEnd):
        out.has_data_end = True
    elif isinstance(rec, R.Footer):
        out.has_footer = True
        if rec.summary_start == 0 and out.statistics is None and out.n_chunks:  # (.wholefile)
            out.truncated = True
            out.problems.append("ends at a killed writer's provisional footer (no summary)")


def _chunk_data(chunk: R.Chunk) -> bytes:
    if chunk.compression == "zstd":
        import zstandard

        data = zstandard.ZstdDecompressor().decompress(
            chunk.data, max_output_size=chunk.uncompressed_size
        )
    elif chunk.compression == "lz4":
        import lz4.frame

        data = lz4.frame.decompress(chunk.data)
    elif chunk.compression == "":
        data = chunk.data
    else:
        raise ValueError(f"unsupported chunk compression '{chunk.compression}'")
    if len(data) != chunk.uncompressed_size:
        raise ValueError("chunk size does not match its header")
    if chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc:
        raise ValueError("chunk CRC mismatch")
    return data


def _parse_chunk(data: bytes, found: _Found) -> None:
    """Parse a chunk's records into ``found``: schemas, channels and, per channel, each
    message's log time and payload offsets (no Python object per message's bytes)."""
    schemas, channels, messages = found
    pos, end = 0, len(data)
    rec_head, msg_head = _REC_HEAD.unpack_from, _MSG_HEAD.unpack_from
    while pos < end:
        op, length = rec_head(data, pos)
        body = pos + 9
        pos = body + length
        if pos > end:
            raise ValueError("record runs past the end of its chunk")
        if op == 0x05:
            cid, _seq, log_time, _pub = msg_head(data, body)
            m = messages.get(cid)
            if m is None:
                m = messages[cid] = ([], [], [])
            m[0].append(log_time)
            m[1].append(body + 22)
            m[2].append(pos)
        elif op == 0x03:
            sid, p = struct.unpack_from("<H", data, body)[0], body + 2
            name, p = _string(data, p)
            enc, p = _string(data, p)
            n = struct.unpack_from("<I", data, p)[0]
            schemas[sid] = (name, enc, data[p + 4 : p + 4 + n])
        elif op == 0x04:
            cid, sid = struct.unpack_from("<HH", data, body)
            topic, p = _string(data, body + 4)
            enc, p = _string(data, p)
            channels[cid] = (topic, enc, sid)


def _string(data: bytes, pos: int) -> tuple[str, int]:
    n = struct.unpack_from("<I", data, pos)[0]
    return data[pos + 4 : pos + 4 + n].decode(), pos + 4 + n


def _check_references(out: McapContents) -> None:
    for cid, (topic, _enc, sid) in out.channels.items():
        if sid and sid not in out.schemas:
            out.problems.append(f"channel {cid} ({topic}) names schema {sid}, not in the file")
    for cid in out.messages:
        if cid not in out.channels:
            out.problems.append(f"messages on channel {cid}, which is not in the file")
    st = out.statistics
    if st is not None:
        counted = sum(len(m) for m in out.messages.values())
        if st.message_count != counted:
            out.problems.append(
                f"statistics count {st.message_count} messages, the file holds {counted}"
            )
        for cid, n in st.channel_message_counts.items():
            if len(out.messages.get(cid, ())) != n:
                out.problems.append(f"statistics: channel {cid} count {n} does not match")
        if st.chunk_count != out.n_chunks:
            out.problems.append(f"statistics count {st.chunk_count} chunks, read {out.n_chunks}")
    elif out.has_footer:
        out.problems.append("no statistics record in the summary section")
    if out.has_footer and out.n_chunk_indexes != out.n_chunks:
        out.problems.append(f"{out.n_chunk_indexes} chunk indexes for {out.n_chunks} chunks")


def check_mcap(path: str | Path) -> McapCheck:
    """Integrity of an MCAP file: magic, every record and chunk CRC, footer, schema and
    channel references, statistics against the messages actually present."""
    c = scan_mcap(path)
    counts = c.topic_counts()
    return McapCheck(
        path=str(path),
        ok=not c.problems and not c.truncated,
        truncated=c.truncated,
        problems=list(c.problems),
        n_messages=sum(counts.values()),
        n_chunks=c.n_chunks,
        topics=counts,
    )


def read_mcap(path: str | Path) -> S.RunData:
    """A csa run log (``csa.log/1``) as :class:`~csa_cli.logs.schema.RunData`.

    Raises FormatError when the file is not an MCAP or holds no csa config or ticks;
    a truncated file gives ``complete=False`` and a warning.
    """
    src = str(path)
    c = scan_mcap(path)
    warnings: list[str] = []
    if c.truncated:
        warnings.append(f"{src}: log is truncated ({c.problems[0] if c.problems else ''})")
    cfg_msgs = c.by_topic(S.TOPIC_CONFIG)
    if not cfg_msgs:
        if c.truncated:
            raise FormatError(src, "truncated before the run's config could be read")
        raise FormatError(src, f"no {S.TOPIC_CONFIG} message: not a csa run log")
    try:
        header = json.loads(cfg_msgs[0][1])
    except ValueError:
        if any(enc == "cdr" for _t, enc, _s in c.channels.values()):
            raise FormatError(
                src, "a ROS 2 log (log.ros2.mcap): csa reads a run's log.mcap"
            ) from None
        raise FormatError(src, "not valid JSON", S.TOPIC_CONFIG) from None
    if not isinstance(header, dict) or header.get("format") != S.LOG_FORMAT:
        got = header.get("format") if isinstance(header, dict) else header
        raise FormatError(src, f"expected format '{S.LOG_FORMAT}', got {got!r}", S.TOPIC_CONFIG)
    config = header.get("config")
    if not isinstance(config, dict):
        raise FormatError(src, "expected a mapping", f"{S.TOPIC_CONFIG}.config")
    ticks = _read_ticks(c, src)
    segments = [json.loads(d) for _t, d in sorted(c.by_topic(S.TOPIC_SEGMENT))]
    ticks["segment_name"] = _segment_names(ticks["t"], segments)
    events = []
    for _t, d in sorted(c.by_topic(S.TOPIC_EVENT)):
        e = json.loads(d)
        events.append(S.Event(float(e["t"]), str(e["name"]), e.get("detail")))
    summary = None
    complete = not c.truncated
    sm = c.by_topic(S.TOPIC_SUMMARY)
    if sm:
        msg = json.loads(sm[-1][1])
        summary = msg.get("summary")
        if not msg.get("complete", summary is not None):
            complete = False
            warnings.append(f"{src}: the run ended without a summary (stopped early)")
    else:
        complete = False
        if not c.truncated:
            warnings.append(f"{src}: no {S.TOPIC_SUMMARY} message")
    if not c.truncated and c.problems:
        warnings += [f"{src}: {p}" for p in c.problems]
    return S.RunData(
        path=src,
        config=config,
        ticks=ticks,
        events=events,
        segments=segments,
        summary=summary,
        complete=complete,
        warnings=warnings,
        link_names=tuple(header.get("link_names") or ()),
    )


def _read_ticks(c: McapContents, src: str) -> dict[str, np.ndarray]:
    cids = [cid for cid, (topic, _e, _s) in c.channels.items() if topic == S.TOPIC_TICK]
    if not cids:
        if c.truncated:
            raise FormatError(src, "truncated before its first complete chunk of ticks")
        raise FormatError(src, f"no {S.TOPIC_TICK} channel: not a csa run log")
    for cid in cids:
        _topic, enc, sid = c.channels[cid]
        name = c.schemas.get(sid, ("",))[0]
        if enc != "protobuf" or name != SCHEMA_NAME:
            raise FormatError(
                src,
                f"expected protobuf {SCHEMA_NAME}, got {enc} {name or '(no schema)'}",
                S.TOPIC_TICK,
            )
    chans = [c.messages[cid] for cid in cids if len(c.messages.get(cid, ()))]
    if not chans:
        raise FormatError(src, "no ticks in the log" + (" (truncated)" if c.truncated else ""))
    cols = None
    if len(chans) == 1 and np.all(np.diff(chans[0].log_times().astype(np.int64)) >= 0):
        for size in LAYOUT_SIZES:  # this writer's layout, or an earlier one's
            rows = chans[0].rows(size)  # already in log-time order: no sort needed
            if rows is not None:
                cols = decode_block(memoryview(rows).cast("B"))
                break
    if cols is None:
        datas = [d for _t, d in sorted(c.by_topic(S.TOPIC_TICK), key=lambda m: m[0])]
        cols = decode_block(b"".join(datas))
    if cols is None:
        try:
            cols = decode_generic(datas)
        except (ValueError, IndexError, struct.error) as exc:
            raise FormatError(src, f"undecodable csa.Tick message ({exc})", S.TOPIC_TICK) from None
    order = np.argsort(cols["t"], kind="stable")
    if np.any(order != np.arange(len(order))):
        cols = {k: v[order] for k, v in cols.items()}
    return cols


def _segment_names(t: np.ndarray, segments: list[dict]) -> np.ndarray:
    if not segments:
        return np.full(len(t), "", dtype=object)
    starts = np.array([s["t"] for s in segments])
    names = np.array([s.get("segment_name", "") for s in segments], dtype=object)
    idx = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(segments) - 1)
    return names[idx]
