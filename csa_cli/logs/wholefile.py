"""A file for an MCAP writer that only ever leaves whole chunks on disk.

The Foxglove SDK's MCAP writer writes a chunk's header with placeholder lengths, then
the chunk, then seeks back and patches the lengths (the record's length is known only
after the fact). A run killed in between leaves a chunk of length 0xFFFF...FFFF, and a
file without a footer, which the ``mcap`` library's own reader refuses as a whole.

:class:`WholeChunkFile` is the file-like object handed to the writer instead of a path
(the SDK takes any object with ``write``, ``seek`` and ``flush``): it keeps what the
writer wrote since the last whole chunk in memory and writes it to the file once the
writer has patched a chunk's header and come back to the end (a seek back into the
pending bytes, then a seek to their end). Each such commit is one ``pwrite`` of the
pending bytes followed by a *provisional tail*: a Data End record (CRC 0, "not
computed") and a Footer without a summary section (``summary_start`` 0), then the magic
bytes, so the file on disk is at every moment a valid, summary-less MCAP ending after
its last whole chunk. The next commit writes over the provisional tail; :meth:`close`
writes the writer's own end (Data End, summary section, Footer) over it and cuts the
file there. A completed run's file is byte for byte what the writer wrote.

Only the file-like interface the SDK documents is used; nothing of the writer's own.
"""

from __future__ import annotations

import io
import os
import struct
from pathlib import Path

#: MCAP's magic bytes (the MCAP specification).
MAGIC = b"\x89MCAP0\r\n"
_OP_FOOTER = 0x02
_OP_DATA_END = 0x0F
#: Data End (data_section_crc 0), Footer (summary_start 0, summary_offset_start 0,
#: summary_crc 0), magic: the end of a summary-less MCAP file.
PROVISIONAL_TAIL = (
    struct.pack("<BQI", _OP_DATA_END, 4, 0) + struct.pack("<BQQQI", _OP_FOOTER, 20, 0, 0, 0) + MAGIC
)
#: Pending bytes beyond which they are written without waiting for a chunk's patch (a
#: writer that never seeks back, or a record bigger than a chunk): memory stays bounded.
MAX_PENDING = 64 << 20


class WholeChunkFile(io.RawIOBase):
    """Write ``path`` (made or emptied) for an MCAP writer; see the module docstring.

    Parameters
    ----------
    path : str or Path
    """

    def __init__(self, path: str | Path):
        super().__init__()
        try:
            self._fd = os.open(os.fspath(path), os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o666)
        except OSError as exc:  # (its reason alone: the caller names the path)
            raise type(exc)(exc.strerror or str(exc)) from None
        self._base = 0  # file offset of the first pending byte (= bytes committed)
        self._buf = bytearray()  # written since the last commit
        self._pos = 0  # the writer's position (logical file offset)
        self._patching = False  # the writer went back into the pending bytes

    # -- the file-like interface the writer uses -----------------------------------
    def writable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def tell(self) -> int:
        return self._pos

    def write(self, b) -> int:
        data = memoryview(b).cast("B")
        off = self._pos - self._base
        if off < 0:  # (the writer went back before the last commit: not seen in practice)
            raise io.UnsupportedOperation("cannot write before the last whole chunk")
        n = len(data)
        if off == len(self._buf):
            self._buf += data
        else:
            self._buf[off : off + n] = data
        self._pos += n
        if not self._patching and len(self._buf) > MAX_PENDING:
            self._commit()
        return n

    def seek(self, offset: int, whence: int = io.SEEK_SET) -> int:
        end = self._base + len(self._buf)
        if whence == io.SEEK_SET:
            new = offset
        elif whence == io.SEEK_CUR:
            new = self._pos + offset
        elif whence == io.SEEK_END:
            new = end + offset
        else:
            raise ValueError(f"bad whence {whence!r}")
        if new < self._base or new > end:
            raise io.UnsupportedOperation(f"cannot seek to {new} (pending {self._base}..{end})")
        if new < end:
            self._patching = True
        elif self._patching:  # a chunk's header patched, back at the end: it is whole
            self._patching = False
            self._pos = new
            self._commit()
        self._pos = new
        return new

    def flush(self) -> None:
        """Nothing to do: pending bytes wait for a whole chunk (or :meth:`close`)."""

    def close(self) -> None:
        """Write what is pending (the writer's end of file) and cut the file there."""
        if self.closed:
            return
        try:
            os.pwrite(self._fd, bytes(self._buf), self._base)
            self._base += len(self._buf)
            self._buf.clear()
            os.ftruncate(self._fd, self._base)
        finally:
            os.close(self._fd)
            super().close()

    # -- commits ------------------------------------------------------------------------
    def commit(self) -> None:
        """Put what is pending on disk now (with a provisional tail): for a caller that
        knows the writer is between records (after the header and metadata, before the
        first chunk). Nothing while a chunk's header is being patched."""
        if not self._patching:
            self._commit()

    def _commit(self) -> None:
        """Write the pending bytes and a provisional tail in one system call."""
        if not self._buf:
            return
        data = bytes(self._buf) + PROVISIONAL_TAIL
        done = 0
        while done < len(data):  # (a short write is continued)
            done += os.pwrite(self._fd, data[done:], self._base + done)
        self._base += len(self._buf)
        self._buf.clear()
