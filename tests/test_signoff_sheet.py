"""The report as a sign-off sheet, and runs list/show/compare: the header (date, rig and kernel, target
and sha256, method and options, version), a per-channel table of every criterion against its limit
with pass/fail, the bands on their plots, the final drive against the rig's limits."""
from __future__ import annotations

import io
import json

import numpy as np
import pytest
from rclpy.parameter import Parameter


@pytest.fixture(scope="module")
def outdir(tmp_path_factory):
    """Two runs of iterate in one output directory (in-process rig: the benign linear model):
    QNILC with a damage band and a peak band the last iteration cannot meet, and classical 1.0."""
    import rclpy

    from conftest import next_domain_id
    from ilc_drivefile.iterate import run_iterate
    from ilc_drivefile.node import IlcNode
    from helpers.inprocess import ModelRig

    root = tmp_path_factory.mktemp("signoff")
    codes = []
    for k, params in enumerate(([("damage_ratio_band", [0.8, 1.25]), ("peak_ratio_band", [0.99999, 1.00001]),
                                 ("max_iterations", 2)],
                                [("method", "classical"), ("gain", 1.0)])):
        context = rclpy.Context()
        rclpy.init(context=context, domain_id=next_domain_id())
        node = None
        try:
            node = IlcNode(context=context, node_name=f"ilc_signoff_{k}", parameter_overrides=[
                Parameter("output_dir", value=str(root)), Parameter("identification_s", value=32.0),
                *[Parameter(n, value=v) for n, v in params]])
            node.rig = ModelRig("linear", name="inprocess")
            codes.append(run_iterate(node, io.StringIO(), err=io.StringIO()))
        finally:
            if node is not None:
                node.destroy_node()
            context.try_shutdown()
    runs = sorted(p for p in root.iterdir() if p.is_dir() and not p.is_symlink())
    assert len(runs) == 2, runs
    return {"root": root, "bands": runs[0], "classical": runs[1], "codes": codes}


def _main(capsys, *argv):
    from ilc_drivefile.runs_cli import main
    code = main(list(argv))
    cap = capsys.readouterr()
    return code, cap.out, cap.err


@pytest.mark.slow
def test_the_report_is_a_sign_off_sheet(outdir):
    run = outdir["bands"]
    text = (run / "report.md").read_text()
    summary = json.loads((run / "summary.json").read_text())
    from ilc_drivefile.core.campaign import QNILC_PRESETS
    options = json.dumps(QNILC_PRESETS["complex-band"].as_dict(), sort_keys=True, default=str)
    for needle in ("- date: ", "- rig: **inprocess**", "- target: `", "sha256 `", "- method: **qnilc** `complex-band`",
                   f"options `{options}`", "- ilc_drivefile 0.1.0", "## Sign-off (iteration 2): **FAIL**",
                   "| 0.8–1.25 |", "| 0.99999–1.00001 |", "### Final drive against the rig's limits",
                   "![final drive per channel against the rig's drive limits](drive_limits.png)"):
        assert needle in text, needle
    rows = summary["report"]["signoff"]
    assert [r["channel"] for r in rows] == summary["channel_names"]
    last = summary["iterations"][-1]
    for r, e, held in zip(rows, last["rms_error_pct"], last["signoff"]["peak"]):
        assert r["rms_error_pct"] == pytest.approx(e, abs=1e-6) and r["rms"] is (e < 1.0)
        assert r["peak"] is held and r["passed"] is (r["rms"] and r["peak"] and r["damage"])
    assert [r["peak_ratio"] for r in rows] == pytest.approx(last["signoff"]["peak_ratio"], abs=1e-6)
    assert [r["damage_ratio"] for r in rows] == pytest.approx(last["signoff"]["damage_ratio"], abs=1e-6)
    assert not all(r["passed"] for r in rows)                        # the 1e-5 peak band is not met
    drives = summary["report"]["drive"]
    final = np.loadtxt(run / "drive_final.csv", delimiter=",", skiprows=1)[:, 1:]
    for d, c in zip(drives, range(final.shape[1])):
        assert d["peak"] == pytest.approx(np.abs(final[:, c]).max(), rel=1e-5)
        assert d["pct_of_limit"] == pytest.approx(100 * d["peak"] / d["limit"], rel=1e-5) and d["within"]
    for name in ("damage.png", "drive_limits.png", "convergence.png"):
        assert (run / name).stat().st_size > 1000, name


def test_the_bands_are_drawn_on_their_plot_and_a_bar_outside_is_red():
    from ilc_drivefile.report import figures
    plt = figures.pyplot()
    fig, ax = plt.subplots()
    figures._ratio_bars(ax, np.array([0.95, 1.4]), ["a", "b"], (0.8, 1.25), "ratio", "t", "C2")
    (span,) = [p for p in ax.patches if p.get_label().startswith("sign-off band")]
    assert span.get_y() == pytest.approx(0.8) and span.get_height() == pytest.approx(0.45)
    bars = [p for p in ax.patches if p is not span]
    from matplotlib.colors import to_rgba
    assert to_rgba(bars[1].get_facecolor()) == to_rgba("C3") and to_rgba(bars[0].get_facecolor()) == to_rgba("C2")
    plt.close(fig)


def test_runs_list_has_date_rig_method_converged_k_and_playouts(outdir, capsys):
    code, out, _ = _main(capsys, "list", str(outdir["root"]))
    assert code == 0
    head, *lines = out.splitlines()
    for col in ("date", "rig", "method", "conv. k", "last k", "playouts"):
        assert col in head
    rows = {ln.split()[0]: ln.split() for ln in lines}
    bands = json.loads((outdir["bands"] / "summary.json").read_text())
    b = rows[outdir["bands"].name]
    assert b[3] == "inprocess" and b[4:6] == ["qnilc", "complex-band"]
    assert b[-3] == str(bands["iterations"][-1]["k"]) and b[-1] == str(bands["playouts"]["total"])
    c = rows[outdir["classical"].name]
    summary = json.loads((outdir["classical"] / "summary.json").read_text())
    assert c[4:6] == ["classical", "1"] and "converged" in c
    assert c[-4] == str(summary["converged_at_iteration"]) and c[-3] == str(summary["iterations"][-1]["k"])


def test_runs_show_prints_the_same_sign_off_table(outdir, capsys):
    code, out, _ = _main(capsys, "show", str(outdir["bands"]))
    assert code == 0 and "sign-off: FAIL" in out and "0.99999–1.00001" in out and "0.8–1.25" in out
    summary = json.loads((outdir["bands"] / "summary.json").read_text())
    for r in summary["report"]["signoff"]:
        line = next(ln for ln in out.splitlines() if ln.strip().startswith(r["channel"] + " "))
        assert f"{r['rms_error_pct']:.3f}" in line and f"{r['peak_ratio']:.3f}" in line
        assert line.rstrip().endswith("pass" if r["passed"] else "FAIL")
    assert "% of the limit" in out
    code, out, _ = _main(capsys, "show", str(outdir["bands"]), "--json")
    assert json.loads(out)["signoff"] == summary["report"]["signoff"]


def test_runs_compare_puts_two_runs_side_by_side(outdir, capsys):
    a, b = outdir["bands"], outdir["classical"]
    code, out, err = _main(capsys, "compare", str(a), str(b))
    assert code == 0 and err == ""
    assert a.name in out and b.name in out and "qnilc complex-band" in out and "classical 1" in out
    sa, sb = (json.loads((p / "summary.json").read_text()) for p in (a, b))
    playouts = next(ln for ln in out.splitlines() if ln.startswith("playouts"))
    assert f"{sa['playouts']['total']} (+1 identification)" in playouts and f"{sb['playouts']['total']} (+1" in playouts
    signoff = next(ln for ln in out.splitlines() if ln.startswith("sign-off"))
    assert "FAIL" in signoff and "PASS" in signoff
    for it in sa["iterations"]:
        row = next(ln for ln in out.splitlines() if ln.split() and ln.split()[0] == str(it["k"]))
        assert f"{it['rms_error_pct'][0]:.2f}" in row
    code, out, _ = _main(capsys, "compare", str(a), str(b), "--json")
    both = json.loads(out)
    assert both["a"]["signoff"] == sa["report"]["signoff"] and len(both["b"]["iterations"]) == len(sb["iterations"])
    code, _, err = _main(capsys, "compare", str(a))
    assert code == 2 and err.startswith("runs: error: ")
