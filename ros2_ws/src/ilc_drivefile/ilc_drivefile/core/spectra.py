"""A record's spectrum on its first lines only, and back (the per-line products of eqs 13-14 and 19).

The impedance and the FFT-line gains are zero above the control band, so the campaign needs a
record's spectrum only on its first L FFT lines (about a fifth of them for a 50 Hz band at
512 Hz) and turns per-line products on those lines back into records. Transforming
:data:`GROUP` (:data:`GROUP_BACK`) channels at a time keeps the temporaries at a few channels'
spectra instead of the whole record's (177 MB for 24 x 30 min at 512 Hz), and a group's samples share their
cache lines. The numbers are those of ``numpy.fft.rfft``/``irfft``.

A record whose spectrum was just taken is often transformed again (the response change of a
step gives the hindsight gains of eq 26 and then Broyden's dy of eq 19): :class:`SpectrumMemo`
remembers the last few spectra by the array's identity, checked by a fingerprint of its
values, so the second request costs a pass over the samples instead of an FFT. Callers opt in
(``memo=MEMO``) where a second request is expected; every transform looks there first (a
dictionary look-up; the fingerprint is checked only for a remembered array).
"""
from __future__ import annotations

import weakref
from collections import OrderedDict
from typing import Optional

import numpy as np

#: channels transformed together by the forward transforms: one (the smallest temporaries, 7 MB
#: for a channel of 30 min at 512 Hz, where the campaign's memory peaks)
GROUP = 1
#: channels transformed back together: eight, whose samples fill a row's 64-byte cache line (one
#: channel at a time writes every cache line of the record 24 times: 0.48 s against 0.14 s)
GROUP_BACK = 8


#: records smaller than this (elements) are not remembered: their FFT costs less than the check
MEMO_MIN_SIZE = 1 << 20
_PROBES: "OrderedDict[int, np.ndarray]" = OrderedDict()


def _fingerprint(x: np.ndarray) -> bytes:
    """A random projection of every channel (one pass, ``w @ x``): a changed array is noticed."""
    w = _PROBES.get(x.shape[0])
    if w is None:
        w = _PROBES[x.shape[0]] = np.random.default_rng(x.shape[0]).standard_normal(x.shape[0])
        while len(_PROBES) > 2:
            _PROBES.popitem(last=False)
    return (w @ x).tobytes() + str(x.shape).encode() + x.dtype.str.encode()


class SpectrumMemo:
    """The in-band spectra of the last ``size`` records transformed, by array identity.

    An entry lives as long as its array (a weak reference) and is used only while the array's
    fingerprint is unchanged; it holds at least as many lines as any request for a record of
    that length asked for so far, so the next request of another consumer finds them.
    """

    def __init__(self, size: int = 2) -> None:
        self.size = int(size)
        self._entries: "OrderedDict[int, tuple[weakref.ref, tuple, np.ndarray]]" = OrderedDict()
        self._lines: dict[int, int] = {}
        self.hits = self.misses = 0

    def lines_for(self, num_samples: int, lines: int) -> int:
        """The lines to compute for a request of ``lines`` (the most asked for this length)."""
        most = max(self._lines.get(num_samples, 0), int(lines))
        self._lines[num_samples] = most
        return most

    def get(self, x: np.ndarray, lines: int, consume: bool = False) -> Optional[np.ndarray]:
        """The remembered spectrum of ``x`` (at least ``lines`` lines), or None; ``consume``: forget it."""
        if x.size < MEMO_MIN_SIZE:
            return None
        entry = self._entries.get(id(x))
        if entry is None or entry[0]() is not x or entry[2].shape[0] < lines or entry[1] != _fingerprint(x):
            self.misses += 1
            return None
        self.hits += 1
        if consume:
            del self._entries[id(x)]
        else:
            self._entries.move_to_end(id(x))
        return entry[2]

    def put(self, x: np.ndarray, spectrum: np.ndarray) -> None:
        if self.size <= 0 or x.size < MEMO_MIN_SIZE:
            return
        key = id(x)
        try:
            ref = weakref.ref(x, lambda _r, k=key: self._entries.pop(k, None))
        except TypeError:           # not weak-referenceable: not remembered
            return
        self._entries[key] = (ref, _fingerprint(x), spectrum)
        self._entries.move_to_end(key)
        while len(self._entries) > self.size:
            self._entries.popitem(last=False)

    def clear(self) -> None:
        self._entries.clear()


#: the memo the campaign's transforms share
MEMO = SpectrumMemo()


def _rfft_lines(x: np.ndarray, lines: int, dtype: type = np.complex128) -> np.ndarray:
    out = np.empty((lines, x.shape[1]), dtype=dtype)
    for c in range(0, x.shape[1], GROUP):
        out[:, c:c + GROUP] = np.fft.rfft(x[:, c:c + GROUP], axis=0)[:lines]
    return out


def inband_spectrum(x: np.ndarray, lines: int, dtype: type = np.complex128, *,
                    memo: Optional[SpectrumMemo] = None, consume: bool = False) -> np.ndarray:
    """``numpy.fft.rfft(x, axis=0)[:lines]`` (samples x channels -> lines x channels) as ``dtype``.

    With ``memo``: taken from it when the same array was transformed recently (and forgotten
    there when ``consume``), else remembered there unless ``consume`` (see :class:`SpectrumMemo`).
    """
    total = x.shape[0] // 2 + 1
    if not 0 <= lines <= total:
        raise ValueError(f"{lines} lines for a record with {total} FFT lines")
    if memo is None:
        known = MEMO.get(x, lines)                # a record someone registered (e.g. the target)
        return known[:lines].astype(dtype) if known is not None else _rfft_lines(x, lines, dtype)
    most = memo.lines_for(x.shape[0], lines)      # so the next first request covers this one too
    spec = memo.get(x, lines, consume=consume)
    if spec is not None:
        return spec[:lines].astype(dtype)
    if consume:
        return _rfft_lines(x, lines, dtype)
    spec = _rfft_lines(x, most)
    memo.put(x, spec)
    return spec[:lines].astype(dtype)


def line_power(x: np.ndarray) -> np.ndarray:
    """Per channel, sum over every FFT line of |rfft(x)|^2, from the samples (Parseval).

    One-sided: (n sum x^2 + |X_0|^2 + |X_n/2|^2) / 2 (the Nyquist line only for even n);
    one pass over ``x`` (samples x channels), no transform.
    """
    n = x.shape[0]
    nyq = (x[0::2].sum(axis=0) - x[1::2].sum(axis=0)) ** 2 if n % 2 == 0 else 0.0
    return 0.5 * (n * np.einsum("ij,ij->j", x, x) + x.sum(axis=0) ** 2 + nyq)


def record_from_lines(spectrum: np.ndarray, num_samples: int) -> np.ndarray:
    """``numpy.fft.irfft`` of a spectrum given on its first lines (zero above): lines -> samples, per channel."""
    total = num_samples // 2 + 1
    lines = spectrum.shape[0]
    if lines > total:
        raise ValueError(f"{lines} lines for a record with {total} FFT lines")
    out = np.empty((num_samples, spectrum.shape[1]))
    buf = np.zeros((total, min(GROUP_BACK, spectrum.shape[1])), dtype=np.complex128)
    for c in range(0, spectrum.shape[1], GROUP_BACK):
        g = min(GROUP_BACK, spectrum.shape[1] - c)
        buf[:lines, :g] = spectrum[:, c:c + g]
        out[:, c:c + g] = np.fft.irfft(buf[:, :g], n=num_samples, axis=0)
    return out


def filter_by_lines(x: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """``irfft(rfft(x, axis=0) * scale[:, None])``: a record filtered by a per-line factor (one per FFT line).

    Only the lines up to the last non-zero factor are transformed back.
    """
    nz = np.flatnonzero(scale)
    lines = int(nz[-1]) + 1 if nz.size else 0
    spec = _rfft_lines(x, lines)
    spec *= scale[:lines, None]
    return record_from_lines(spec, x.shape[0])
