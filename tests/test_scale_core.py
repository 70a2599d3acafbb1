"""The core at full-vehicle scale: every streamed, chunked or lower-precision computation equals
the straightforward one it replaced (on small cases), and the precision of a complex64 impedance.

Wall-clock and memory figures are not tested here: scripts/benchmark_scale measures them.
"""
from __future__ import annotations

import numpy as np
import pytest

from ilc_drivefile.core import spectra
from ilc_drivefile.core.campaign.limits import LimitGuard, largest_scale, within
from ilc_drivefile.core.frf import FrfEstimate, h1_frf, interpolate_lines, interpolated_matvec
from ilc_drivefile.core.ilc import apply_lines, broyden_lines, line_matvec, weighted_inner
from ilc_drivefile.core.spectra import line_power
from ilc_drivefile.core.stepgains import band_gains
from ilc_drivefile.core.impedance import Impedance, record_impedance
from ilc_drivefile.core.signals import relative_rms_error_pct

RNG = np.random.default_rng(11)


def _h1_einsum(drive, response, fs, nfft):
    """The H1 estimate as it was: every segment's spectra at once, einsum (the reference)."""
    from scipy.signal import get_window
    step = nfft // 2
    win = get_window("hann", nfft)

    def segs(x):
        starts = np.arange(0, x.shape[0] - nfft + 1, step)
        seg = x[starts[:, None] + np.arange(nfft)[None, :]]
        seg = seg - seg.mean(axis=1, keepdims=True)
        return np.fft.rfft(seg * win[None, :, None], axis=1)
    u, y = segs(drive), segs(response)
    s_yu = np.einsum("sfm,sfa->fma", y, u.conj())
    s_uu = np.einsum("sfa,sfb->fab", u, u.conj())
    n = drive.shape[1]
    reg = 1e-12 * np.trace(s_uu, axis1=1, axis2=2).real[:, None, None] * np.eye(n) / n
    g = np.linalg.solve(np.swapaxes(s_uu + reg, 1, 2), np.swapaxes(s_yu, 1, 2))
    return np.swapaxes(g, 1, 2), np.einsum("sfm,sfm->fm", y, y.conj()).real


@pytest.mark.parametrize("channels,blocks", [(3, 1 << 25), (4, 1)])
def test_streamed_h1_equals_all_segments_at_once(monkeypatch, channels, blocks):
    import ilc_drivefile.core.frf as frf
    monkeypatch.setattr(frf, "SEGMENT_BLOCK_BYTES", blocks)      # 1: one segment per block
    u = RNG.standard_normal((6000, channels))
    y = u @ RNG.standard_normal((channels, channels)) + 0.05 * RNG.standard_normal((6000, channels))
    est = h1_frf(u, y, 256.0, nfft=256)
    g, _ = _h1_einsum(u, y, 256.0, 256)
    assert est.averages == 45
    np.testing.assert_allclose(est.frf, g, rtol=0, atol=1e-10 * np.abs(g).max())


def _interp_reference(f, v, q):
    flat = v.reshape(v.shape[0], -1)
    out = np.empty((q.size, flat.shape[1]), dtype=complex)
    for j in range(flat.shape[1]):
        out[:, j] = (np.interp(q, f, flat[:, j].real, left=0.0, right=0.0)
                     + 1j * np.interp(q, f, flat[:, j].imag, left=0.0, right=0.0))
    return out.reshape((q.size,) + v.shape[1:])


def test_interpolation_per_interval_equals_np_interp_sorted_unsorted_and_outside():
    f = np.linspace(0.0, 10.0, 21)
    v = RNG.standard_normal((21, 3, 2)) + 1j * RNG.standard_normal((21, 3, 2))
    q = np.sort(RNG.uniform(-1.0, 11.0, 400))
    np.testing.assert_allclose(interpolate_lines(f, v, q), _interp_reference(f, v, q), rtol=0, atol=1e-14)
    shuffled = RNG.permutation(q)
    np.testing.assert_allclose(interpolate_lines(f, v, shuffled), _interp_reference(f, v, shuffled), atol=1e-14)
    c64 = interpolate_lines(f, v, q, dtype=np.complex64)
    assert c64.dtype == np.complex64
    np.testing.assert_allclose(c64, _interp_reference(f, v, q), atol=1e-6)


def test_interpolated_matvec_is_the_matvec_of_the_interpolated_lines():
    f = np.linspace(0.0, 50.0, 101)
    v = RNG.standard_normal((101, 4, 3)) + 1j * RNG.standard_normal((101, 4, 3))
    q = np.linspace(0.0, 52.0, 3000)
    x = RNG.standard_normal((3000, 3)) + 1j * RNG.standard_normal((3000, 3))
    ref = line_matvec(interpolate_lines(f, v, q), x)
    np.testing.assert_allclose(interpolated_matvec(f, v, q, x), ref, rtol=0, atol=1e-12 * np.abs(ref).max())


def test_in_band_spectra_and_back_equal_the_whole_record_transforms():
    x = RNG.standard_normal((1001, 5))
    full = np.fft.rfft(x, axis=0)
    np.testing.assert_allclose(spectra.inband_spectrum(x, 120), full[:120], rtol=1e-13, atol=1e-12)
    padded = np.zeros_like(full)
    padded[:120] = full[:120]
    np.testing.assert_allclose(spectra.record_from_lines(full[:120], 1001), np.fft.irfft(padded, 1001, axis=0),
                               atol=1e-12)
    scale = np.zeros(full.shape[0], dtype=complex)
    scale[3:200] = 0.7 - 0.2j
    np.testing.assert_allclose(spectra.filter_by_lines(x, scale), np.fft.irfft(full * scale[:, None], 1001, axis=0),
                               atol=1e-12)
    with pytest.raises(ValueError, match="lines for a record"):
        spectra.inband_spectrum(x, 502)


def test_a_pair_makes_each_spectrum_once_and_as_the_record_transforms():
    from ilc_drivefile.core.campaign import CampaignConfig
    from ilc_drivefile.core.campaign.context import make_context
    from ilc_drivefile.core.campaign.pair import Pair
    target = RNG.standard_normal((900, 3))
    ctx = make_context(target, CampaignConfig(lead_s=0.5), 256.0)
    response = RNG.standard_normal((ctx.num_samples, 3))
    change = RNG.standard_normal((ctx.num_samples, 3))
    pair = Pair(ctx, ctx.tracking_error(response), change, lines=60)
    e = ctx.error(response)
    np.testing.assert_allclose(pair.error_lines(), np.fft.rfft(e, axis=0)[:60], rtol=1e-12, atol=1e-9)
    assert pair.error_lines() is pair.error_lines()                    # made once
    wide = pair.change_lines(80)
    np.testing.assert_array_equal(pair.change_lines(), wide[:60])      # the wider one serves the narrower
    np.testing.assert_allclose(wide, np.fft.rfft(change, axis=0)[:80], rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(pair.target_lines(), np.fft.rfft(ctx.target_ext, axis=0)[:60], rtol=1e-12, atol=1e-9)


def _small_impedance(dtype):
    lines = 200
    z = (RNG.standard_normal((lines, 3, 3)) + 1j * RNG.standard_normal((lines, 3, 3))) * 0.3
    z += np.eye(3)[None]
    return z.astype(dtype)


def test_complex64_impedance_applies_and_learns_like_complex128():
    """apply (eqs 13-14) and Broyden (eq 19) in complex64 agree with complex128 to ~1e-6 relative."""
    z128 = _small_impedance(np.complex128)
    z64 = z128.astype(np.complex64)
    e = RNG.standard_normal((1024, 3))
    d128, d64 = apply_lines(z128, e), apply_lines(z64, e)
    assert np.abs(d64 - d128).max() < 2e-6 * np.abs(d128).max()
    s = np.fft.rfft(RNG.standard_normal((1024, 3)), axis=0)[:200]
    dy = np.fft.rfft(RNG.standard_normal((1024, 3)), axis=0)[:200]
    m128, m64 = broyden_lines(z128, s, dy), broyden_lines(z64, s, dy)
    np.testing.assert_array_equal(m128, m64)
    assert np.abs(z64 - z128).max() < 1e-5 * np.abs(z128).max()
    secant64 = np.matmul(z64.astype(np.complex128), dy[:, :, None])[..., 0]
    assert np.abs(secant64[m64] - s[m64]).max() < 1e-4 * np.abs(s).max()     # Z_{k+1} dy = s, to complex64


def test_impedance_broyden_in_place_equals_the_copying_update():
    from ilc_drivefile.core.ilc import broyden_update
    z = _small_impedance(np.complex128)
    u, y = RNG.standard_normal((398, 3)), RNG.standard_normal((398, 3))
    ref, mask = broyden_update(z, u, y)
    imp = Impedance(z.copy(), 398)
    np.testing.assert_array_equal(imp.broyden_update(u, y), mask)
    np.testing.assert_allclose(imp.lines, ref, rtol=0, atol=1e-13)
    imp.lines = np.zeros_like(z)                      # new lines: the active lines are found again
    assert not imp.active.any()


def _line_gains_reference(error, increment, played, w, band_index):
    de = np.fft.rfft(increment, axis=0) * w[None, :]
    ee = np.fft.rfft(error, axis=0) * w[None, :]
    nb = int(band_index.max()) + 1
    tot = np.sum(np.abs(de) ** 2)
    sel = band_index >= 0
    glob = np.sum(de[sel].conj() * ee[sel]) / np.sum(np.abs(de[sel]) ** 2)
    out = []
    for b in range(nb):
        m = band_index == b
        den = np.sum(np.abs(de[m]) ** 2)
        num = np.sum(de[m].conj() * ee[m])
        out.append(played * (num / den if den > 1e-6 * tot else glob))
    return np.array(out)


def test_band_gains_from_per_line_sums_equal_the_full_spectra():
    from ilc_drivefile.core.stepgains import band_lines
    n, fs = 2048, 256.0
    e, dy = RNG.standard_normal((n, 3)), RNG.standard_normal((n, 3))
    w = np.array([1.0, 0.5, 2.0])
    bands = band_lines(n, fs, [0.0, 1.0, 3.0, 8.0, 16.0, 50.0])
    lines = int(np.flatnonzero(bands >= 0)[-1]) + 1
    g = band_gains(np.fft.rfft(e, axis=0)[:lines], np.fft.rfft(dy, axis=0)[:lines], float(line_power(dy) @ w ** 2),
                   w, bands, np.array([0.7])).gains
    np.testing.assert_allclose(g, _line_gains_reference(e, dy, 0.7, w, bands), rtol=1e-10)


def _largest_scale_reference(current, step, limits):
    """largest_scale as it was: the whole record at once."""
    lim = np.asarray(limits)[None, :] * (1.0 - 1e-6)
    with np.errstate(divide="ignore", invalid="ignore"):
        up = np.where(step > 0, (lim - current) / np.where(step > 0, step, 1.0), np.inf)
        down = np.where(step < 0, (lim + current) / np.where(step < 0, -step, 1.0), np.inf)
    bound = np.minimum(up, down)
    i, c = np.unravel_index(int(np.argmin(bound)), bound.shape)
    s = float(bound[i, c])
    return (1.0, -1, -1) if s >= 1.0 else (max(s, 0.0), int(c), int(i))


def test_limit_guard_in_chunks_with_a_fast_path_equals_the_whole_record_check(monkeypatch):
    import ilc_drivefile.core.campaign.limits as limits
    monkeypatch.setattr(limits, "CHUNK_ROWS", 97)
    n = 4096
    now = 0.2 * RNG.standard_normal((n, 2))
    step = 0.3 * RNG.standard_normal((n, 2))
    for lim in (np.array([5.0, 5.0]), np.array([0.9, 5.0]), np.array([5.0, 0.7])):
        ref = _largest_scale_reference(now, step, lim)
        assert largest_scale(now, step, lim) == ref
        if within(lim, now + step):
            assert ref == (1.0, -1, -1)
        proj = LimitGuard(lim, None).project(now, now + step, None, np.ones(n), np.array([1.0]))
        assert np.all(np.abs(proj.drive) <= lim)
        assert proj.limit.kind == ("drive" if ref[0] < 1 else "")
        if ref[0] < 1:
            assert ref[1] in proj.limit.samples["drive"]                # the binding channel is reported
        else:
            assert proj.drive is now + step or np.array_equal(proj.drive, now + step)


def test_limit_guard_prediction_equals_the_stored_frf_lines():
    n = 4096
    step = 0.3 * RNG.standard_normal((n, 2))
    freqs = np.fft.rfftfreq(256, 1 / 256.0)
    frf = (RNG.standard_normal((freqs.size, 2, 2)) + 1j * RNG.standard_normal((freqs.size, 2, 2))) * 0.2
    frf += np.eye(2)[None]
    est = FrfEstimate(freqs, frf, np.ones((freqs.size, 2)), np.ones(2), np.ones(2), 4)
    guard = LimitGuard(np.array([100.0, 100.0]), np.array([100.0, 100.0]))
    assert guard.needs_estimate
    guard.use_estimate(est, 256.0, n, (0.5, 50.0))
    assert not guard.needs_estimate
    lines_f = np.fft.rfftfreq(n, 1 / 256.0)
    stored = int(np.searchsorted(lines_f, 50.0, side="right"))
    inband = freqs <= 50.0
    ref = apply_lines(interpolate_lines(freqs[inband], frf[inband], lines_f[:stored]), step)
    np.testing.assert_allclose(guard.predicted_step(step), ref, rtol=0, atol=1e-12 * np.abs(ref).max())
    y0 = 0.2 * RNG.standard_normal((n, 2))                          # inside; the step would cross
    tight = LimitGuard(None, np.array([1.5, 100.0]))
    tight.use_estimate(est, 256.0, n, (0.5, 50.0))
    proj = tight.project(np.zeros((n, 2)), 3.0 * step, y0, np.ones(n), np.array([1.0]))
    assert proj.limit.kind == "response" and 0 in proj.limit.samples["response"]
    predicted = y0 + tight.predicted_step(proj.drive) * proj.limit.scale
    assert np.all(np.abs(predicted[:, 0]) <= 1.5 + 1e-9)             # the prediction kept inside


def test_chunked_error_sums_equal_the_whole_record_ones():
    from ilc_drivefile.core.campaign import CampaignConfig
    from ilc_drivefile.core.campaign.context import make_context
    target = RNG.standard_normal((3000, 3)) * np.array([1.0, 2.0, 3.0])
    ctx = make_context(target, CampaignConfig(), 256.0)
    y = RNG.standard_normal((ctx.num_samples, 3))
    ext = np.zeros_like(y)
    ext[ctx.section] = target
    np.testing.assert_array_equal(ctx.error(y), ext - y)
    assert ctx.total_error(y) == pytest.approx(weighted_inner(ext - y, ext - y, ctx.weights), rel=1e-12)
    err = np.sqrt(np.mean((target - y[ctx.section]) ** 2, axis=0))
    np.testing.assert_allclose(relative_rms_error_pct(target, y[ctx.section]),
                               100 * err / np.sqrt(np.mean(target ** 2, axis=0)), rtol=1e-12)


def test_record_impedance_stores_the_band_in_the_asked_precision():
    freqs = np.fft.rfftfreq(64, 1 / 128.0)
    frf = np.broadcast_to(np.eye(2), (freqs.size, 2, 2)).astype(complex) * 2.0
    est = FrfEstimate(freqs, frf, np.ones((freqs.size, 2)), np.ones(2), np.ones(2), 8)
    z64 = record_impedance(est, band=(1.0, 20.0), sample_rate=128.0, num_samples=4096, dtype=np.complex64)
    z128 = record_impedance(est, band=(1.0, 20.0), sample_rate=128.0, num_samples=4096)
    assert z64.lines.dtype == np.complex64 and z64.nbytes * 2 == z128.nbytes
    np.testing.assert_allclose(z64.lines, z128.lines, atol=1e-7)
    np.testing.assert_allclose(z128.lines[100], 0.5 * np.eye(2), atol=1e-12)    # Z = G^+ in band (eq 2)
