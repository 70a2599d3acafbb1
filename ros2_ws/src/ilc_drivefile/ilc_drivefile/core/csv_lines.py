"""CSV input as text: whole lines and blocks of lines from a binary stream, decoded and checked.

The reader in :mod:`.csv_parse` never holds the whole file: it takes the header a line at a
time and the data a block of about a megabyte of whole lines at a time.  Lines end in LF or
CRLF (a file whose lines end in a bare CR is read too).  Text must be UTF-8 (a byte-order mark
is dropped) without NUL bytes; a binary file says so in one line, naming its first bytes.
"""
from __future__ import annotations

from typing import BinaryIO

from .records import InputError, leading_bytes

#: Bytes read from the stream at a time.
READ_BYTES = 1 << 20
#: Longest line accepted (a file without line ends is not a CSV time history).
MAX_LINE_BYTES = 1 << 24
#: Bytes looked at first to tell text from binary and LF from CR line ends.
PEEK_BYTES = 1 << 16
_BOM = b"\xef\xbb\xbf"


def _not_text(source: str, start: bytes, what: str) -> InputError:
    return InputError(source, "encoding", f"not a text file (starts with bytes {leading_bytes(start)}): {what}")


def _utf8_error(source: str, raw: bytes, index: int, offset: int) -> InputError:
    return InputError(source, "encoding", f"not UTF-8 text (byte 0x{raw[index]:02x} at offset {offset})")


def peek(fh: BinaryIO, source: str) -> bytes:
    """Line end of the stream (``b"\\n"`` or ``b"\\r"``), after checking that its start is text.

    A NUL byte in the first 64 kB, or a start that is not UTF-8, means a binary file: the
    message names its first bytes (a PNG renamed ``.csv`` says ``starts with bytes 89 50 4e 47``).

    Parameters
    ----------
    fh : BinaryIO
        The stream, at its start; left at its start.
    source : str
        The file, for messages.

    Returns
    -------
    bytes
        The line terminator to split on.
    """
    start = fh.read(PEEK_BYTES)
    fh.seek(0)
    nul = start.find(b"\0")
    if nul >= 0:
        raise _not_text(source, start, f"NUL byte at offset {nul}")
    try:
        start.decode("utf-8")
    except UnicodeDecodeError as exc:
        if exc.start < 4:
            raise _not_text(source, start, f"byte 0x{start[exc.start]:02x} at offset {exc.start} is not UTF-8") from None
        if exc.start < len(start) - 3:  # not just a character cut at the end of the peek
            raise _utf8_error(source, start, exc.start, exc.start) from None
    if b"\n" not in start and b"\r" in start:
        return b"\r"
    return b"\n"


def decode(raw: bytes, offset: int, source: str) -> str:
    """Text of ``raw`` (found at byte ``offset`` of the file); InputError if NUL or not UTF-8.

    Parameters
    ----------
    raw : bytes
        Whole lines.
    offset : int
        Their position in the file, for messages.
    source : str
        The file.

    Returns
    -------
    str
        The decoded text.
    """
    nul = raw.find(b"\0")
    if nul >= 0:
        raise InputError(source, "encoding", f"contains NUL characters (not a text file), at offset {offset + nul}")
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise _utf8_error(source, raw, exc.start, offset + exc.start) from None


def count_lines(fh: BinaryIO, eol: bytes) -> int:
    """Number of lines in the stream (the last may lack its terminator); leaves it at its start.

    Parameters
    ----------
    fh : BinaryIO
        The stream, at its start.
    eol : bytes
        Line terminator.

    Returns
    -------
    int
        Lines, read a megabyte at a time (nothing is kept).
    """
    total = 0
    last = b""
    while True:
        chunk = fh.read(READ_BYTES)
        if not chunk:
            break
        total += chunk.count(eol)
        last = chunk[-1:]
    fh.seek(0)
    return total + (1 if last and last != eol else 0)


class LineSource:
    """Whole lines, one at a time or a block at a time, from a binary stream.

    Parameters
    ----------
    fh : BinaryIO
        The stream, at its start (a UTF-8 byte-order mark there is skipped).
    source : str
        The file, for messages.
    eol : bytes
        Line terminator, one byte (from :func:`peek`).

    Attributes
    ----------
    lineno : int
        Lines handed out so far (the number of the last one).
    offset : int
        Bytes of the stream handed out (or skipped) so far.
    """

    def __init__(self, fh: BinaryIO, source: str, eol: bytes) -> None:
        self._fh = fh
        self._source = source
        self._eol = eol
        self._buf = bytearray()
        self._pos = 0
        self._eof = False
        self.lineno = 0
        self.offset = 0
        self._more()
        if self._buf.startswith(_BOM):
            self._pos = self.offset = len(_BOM)

    def _more(self) -> bool:
        """Read more of the stream into the buffer (dropping what was handed out); False at its end."""
        if self._eof:
            return False
        chunk = self._fh.read(READ_BYTES)
        if not chunk:
            self._eof = True
            return False
        del self._buf[:self._pos]
        self._pos = 0
        self._buf += chunk
        return True

    def _end_of_line(self, start: int) -> int:
        """Index in the buffer just past the first terminator at or after ``self._pos + start``."""
        search = self._pos + start
        while True:
            i = self._buf.find(self._eol, search)
            if i >= 0:
                return i + 1
            if len(self._buf) - self._pos > MAX_LINE_BYTES:
                raise InputError(self._source, f"line {self.lineno + 1}",
                                 f"longer than {MAX_LINE_BYTES >> 20} MB: not a CSV time history")
            searched = len(self._buf) - self._pos
            if not self._more():
                return len(self._buf)
            search = self._pos + searched

    def _take(self, end: int) -> tuple[int, str]:
        """Hand out the buffer up to ``end``: the number of its first line and its text."""
        raw = bytes(self._buf[self._pos:end])
        first, offset = self.lineno + 1, self.offset
        self.lineno += raw.count(self._eol) + (0 if raw.endswith(self._eol) else 1)
        self.offset += len(raw)
        self._pos = end
        return first, decode(raw, offset, self._source)

    def line(self) -> tuple[int, str] | None:
        """The next line, decoded.

        Returns
        -------
        tuple of (int, str) or None
            Its number and its text (with its terminator); None at the end of the stream.
        """
        if self._pos >= len(self._buf) and not self._more():
            return None
        return self._take(self._end_of_line(0))

    def unread(self, text: str) -> None:
        """Give back the last line returned by :meth:`line`.

        Parameters
        ----------
        text : str
            That line, exactly as returned.
        """
        raw = text.encode("utf-8")
        self._buf = bytearray(raw) + self._buf[self._pos:]
        self._pos = 0
        self.lineno -= 1
        self.offset -= len(raw)

    def block(self, size: int | None = None) -> tuple[int, str] | None:
        """About ``size`` bytes of whole lines, decoded.

        Parameters
        ----------
        size : int, optional
            Bytes wanted (default :data:`READ_BYTES`); the block ends at the first line end after.

        Returns
        -------
        tuple of (int, str) or None
            The number of its first line and the text; None at the end of the stream.
        """
        size = READ_BYTES if size is None else size
        while len(self._buf) - self._pos < size and self._more():
            pass
        if self._pos >= len(self._buf):
            return None
        cut = self._buf.rfind(self._eol, self._pos, self._pos + size)
        return self._take(cut + 1 if cut >= 0 else self._end_of_line(size))
