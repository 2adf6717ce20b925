"""report.html: self-contained, rendered in headless Chromium without console errors, figures and equations shown."""

from __future__ import annotations

import base64
import io
import json
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from swingup.cli import main
from swingup.models import paper_pendulum, triple_pendulum
from swingup.models.symbolic_twin import equation_lines
from swingup.viz import write_report
from swingup.viz.report import flatten, render_report

PAPER_ORDER = ("fig7_8_reference", "fig9_open_vs_closed", "fig10_tracking", "gains")

CHROMIUM = next((shutil.which(n) for n in ("chromium", "chromium-browser", "google-chrome") if shutil.which(n)), None)

_PROBE = """
<script>
window.__errors = [];
window.addEventListener("error", function (e) { window.__errors.push(String(e.message || e.type)); }, true);
window.addEventListener("load", function () {
  var all = Array.prototype.slice.call(document.images);
  var imgs = all.filter(function (i) { return !i.classList.contains("equation") && !i.classList.contains("symbol"); });
  var eqs = all.filter(function (i) { return i.classList.contains("equation"); });
  var syms = all.filter(function (i) { return i.classList.contains("symbol"); });
  var info = {n: imgs.length, widths: imgs.map(function (i) { return i.naturalWidth; }),
              eq_widths: eqs.map(function (i) { return i.naturalWidth; }),
              eq_heights: eqs.map(function (i) { return i.naturalHeight; }),
              eq_shown: eqs.map(function (i) { return i.getBoundingClientRect().width; }),
              sym_widths: syms.map(function (i) { return i.naturalWidth; }),
              complete: all.every(function (i) { return i.complete; }), errors: window.__errors};
  document.title = "PROBE " + JSON.stringify(info);
});
</script>
"""


def _folder(tmp_path: Path) -> Path:
    out = tmp_path / "case"
    out.mkdir()
    for k, color in enumerate(((200, 30, 30), (30, 120, 200))):
        img = Image.new("RGB", (320 + 10 * k, 200), color)
        img.save(out / f"fig{k}_test.png")
    frames = [Image.new("P", (64, 48), i * 40) for i in range(4)]
    frames[0].save(out / "swingup.gif", save_all=True, append_images=frames[1:], duration=50, loop=0)
    summary = {
        "case": "paper",
        "timings_s": {"trajectory": 0.2, "total": 1.5},
        "closed_loop": {"success": True, "final_error": {"phi1": 1e-6, "x": -2e-5}, "cost_J": 12.5},
        "config": {"preset": "paper"},
    }
    (out / "summary.json").write_text(json.dumps(summary))
    (out / "config.toml").write_text('preset = "paper"\n[output]\nanimation = true\n')
    return out


def test_report_is_self_contained(tmp_path):
    out = _folder(tmp_path)
    path = write_report(out, system=paper_pendulum())
    text = path.read_text()
    n_eq = len(equation_lines(paper_pendulum()))
    n_sym = 4 + 1  # the symbol of every state and input
    assert text.count('<img class="figure"') == 2 and text.count('<img class="equation"') == n_eq
    assert text.count('<img class="symbol"') == n_sym
    assert text.count("data:image/png;base64,") == 2 + n_eq + n_sym and text.count("data:image/gif;base64,") == 1
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", text)  # nothing from the network
    assert "<script" not in text and "@import" not in text
    assert "\\ddot" in text or "\\begin" in text  # the LaTeX equations
    assert "animation = true" in text and "trajectory" in text and "cost_J" in text


def test_flatten_and_missing_parts(tmp_path):
    assert flatten({"a": {"b": 1, "c": [1, 2]}}) == [("a.b", 1), ("a.c", "1, 2")]
    html = render_report(tmp_path, summary={"case": "x"})
    assert "<title>swingup report: x</title>" in html
    with pytest.raises(ValueError):
        render_report(tmp_path / "missing")


def _render(html_file: Path, tmp_path: Path) -> tuple[dict, str]:
    probe = tmp_path / "probe.html"
    probe.write_text(html_file.read_text().replace("</body>", _PROBE + "</body>"))
    cmd = [
        CHROMIUM,
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--no-first-run",
        "--disable-dev-shm-usage",
        f"--user-data-dir={tmp_path / 'profile'}",
        "--enable-logging=stderr",
        "--v=0",
        "--virtual-time-budget=5000",
        "--dump-dom",
        probe.as_uri(),
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    m = re.search(r"<title>PROBE (.*?)</title>", proc.stdout)
    assert m, f"chromium did not run the page: rc {proc.returncode}\n{proc.stderr[-2000:]}"
    info = json.loads(m.group(1).replace("&quot;", '"'))
    return info, proc.stderr


_RECTS = """
<script>
window.addEventListener("load", function () {
  function box(e) { var r = e.getBoundingClientRect(); return {left: r.left, top: r.top, width: r.width, height: r.height}; }
  var v = document.getElementById("verdict");
  var info = {verdict: v ? box(v) : null,
              figures: Array.prototype.map.call(document.querySelectorAll("img.figure"), box),
              tables: Array.prototype.map.call(document.querySelectorAll("table.result"), box),
              width: document.documentElement.clientWidth, height: document.documentElement.scrollHeight};
  document.title = "RECTS " + JSON.stringify(info);
});
</script>
"""

_CHROMIUM_FLAGS = (
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
    "--disable-sync", "--no-first-run", "--disable-dev-shm-usage", "--hide-scrollbars", "--force-device-scale-factor=1",
)


def _screenshot(html_file: Path, tmp_path: Path, width: int = 1200) -> tuple[Image.Image, dict]:
    """The page's layout (from a script in a copy of it) and a screenshot of the whole page at that layout."""
    page = tmp_path / "rects.html"
    page.write_text(html_file.read_text().replace("</body>", _RECTS + "</body>"))
    size = f"--window-size={width},2000"
    proc = subprocess.run([CHROMIUM, *_CHROMIUM_FLAGS, f"--user-data-dir={tmp_path / 'p1'}", size, "--virtual-time-budget=5000",
                           "--dump-dom", page.as_uri()], capture_output=True, text=True, timeout=60)
    m = re.search(r"<title>RECTS (.*?)</title>", proc.stdout)
    assert m, proc.stderr[-2000:]
    rects = json.loads(m.group(1).replace("&quot;", '"'))
    height = min(int(rects["height"]) + 10, 16000)
    shot = tmp_path / "shot.png"
    proc = subprocess.run([CHROMIUM, *_CHROMIUM_FLAGS, f"--user-data-dir={tmp_path / 'p2'}", f"--window-size={width},{height}",
                           "--virtual-time-budget=5000", f"--screenshot={shot}", html_file.as_uri()], capture_output=True, text=True, timeout=60)
    assert shot.is_file(), proc.stderr[-2000:]
    assert _console_errors(proc.stderr) == []
    return Image.open(shot).convert("RGB"), rects


def _ink(shot: Image.Image, r: dict) -> float:
    """The share of a region's pixels that differ clearly from its most common colour (its background)."""
    box = (int(r["left"]), int(r["top"]), int(r["left"] + r["width"]), int(r["top"] + r["height"]))
    a = np.asarray(shot.crop(box), dtype=np.int16).reshape(-1, 3)
    assert a.shape[0] > 0, r
    colors, counts = np.unique(a, axis=0, return_counts=True)
    background = colors[np.argmax(counts)]
    return float(np.mean(np.max(np.abs(a - background), axis=1) > 48))


def _console_errors(stderr: str) -> list[str]:
    return [ln for ln in stderr.splitlines() if "CONSOLE" in ln or "Uncaught" in ln or "Failed to load resource" in ln]


@pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed (apt-get install chromium)")
def test_report_renders_in_headless_chromium(tmp_path):
    out = _folder(tmp_path)
    path = write_report(out, system=paper_pendulum())
    info, stderr = _render(path, tmp_path)
    assert info["errors"] == [] and _console_errors(stderr) == []
    assert info["n"] == 3 and info["complete"]
    assert info["widths"] == [320, 330, 64]  # PNG figures and the GIF decoded
    assert len(info["eq_widths"]) == len(equation_lines(paper_pendulum()))
    assert all(w > 0 for w in info["eq_widths"]) and all(h > 0 for h in info["eq_heights"])
    assert len(info["sym_widths"]) == 5 and all(w > 0 for w in info["sym_widths"])  # the states' and inputs' symbols


@pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed (apt-get install chromium)")
def test_triple_equations_render_in_headless_chromium(tmp_path):
    out = _folder(tmp_path)
    path = write_report(out, system=triple_pendulum())
    info, stderr = _render(path, tmp_path)
    assert info["errors"] == [] and _console_errors(stderr) == [] and info["complete"]
    assert info["n"] == 3  # the figures and the animation, as before
    pngs = re.findall(r'<img class="equation"[^>]*src="data:image/png;base64,([^"]+)"', path.read_text())
    assert len(info["eq_widths"]) == len(pngs) == len(equation_lines(triple_pendulum())) == 13
    assert all(w > 0 for w in info["eq_widths"]) and all(h > 0 for h in info["eq_heights"])
    sizes = [Image.open(io.BytesIO(base64.b64decode(b))).size for b in pngs]
    assert info["eq_widths"] == [w for w, _ in sizes]  # the browser decoded the PNGs themselves
    assert all(0 < shown <= w for shown, w in zip(info["eq_shown"], info["eq_widths"], strict=True))  # laid out, at most 1:1


@pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed (apt-get install chromium)")
def test_swingup_run_writes_a_report_that_renders(tmp_path, capsys):
    out = tmp_path / "paper"
    assert main(["run", "--out", str(out), "--no-animation"]) == 0
    capsys.readouterr()
    path = out / "report.html"
    assert path.is_file()
    info, stderr = _render(path, tmp_path)
    assert info["errors"] == [] and _console_errors(stderr) == []
    pngs = [out / f"{stem}.png" for stem in PAPER_ORDER]  # shown in the paper's order, not by file name
    assert info["n"] == len(list(out.glob("*.png"))) == len(pngs)
    assert len(info["eq_widths"]) == len(equation_lines(paper_pendulum())) and all(w > 0 for w in info["eq_widths"])
    assert all(w > 0 for w in info["widths"])
    assert np.all(np.array(info["widths"]) == [Image.open(p).size[0] for p in pngs])
    # the screenshot: the verdict panel first, above the fold, and every figure drawn (not blank)
    shot, rects = _screenshot(path, tmp_path)
    verdict = rects["verdict"]
    assert verdict["top"] < 200 and all(verdict["top"] < f["top"] for f in rects["figures"])
    for region in [verdict, *rects["figures"], *rects["tables"]]:
        assert _ink(shot, region) > 0.01, region
    margin = {"left": rects["width"] - 40, "top": 0, "width": 30, "height": min(rects["height"], shot.height)}
    assert _ink(shot, margin) == 0.0  # the measure sees an empty region as empty


# ------------------------------------------------------------------------------------- verdict, order, formats
def _run_summary(success: bool = True) -> dict:
    return {
        "case": "paper",
        "timings_s": {"trajectory": 0.08, "TV-LQR": 0.005, "total": 1.9},
        "closed_loop": {"success": success, "failure": None if success else "diverged", "final_error": {"phi1": 2e-6, "dphi1": 1e-6, "x": 7.7e-5, "dx": -4e-5},
                        "max_tracking_error": {"phi1": 0.01, "dphi1": 0.1, "x": 0.002, "dx": 0.01}, "cost_J": 0.0188, "max_abs_u": 7.0},
        "open_loop": {"success": False, "final_error": {"phi1": -0.55, "dphi1": -2.6, "x": 1e-5, "dx": 4e-6}},
    }


def test_the_report_opens_with_the_verdict(tmp_path):
    html = render_report(tmp_path, system=paper_pendulum(), summary=_run_summary())
    body = html[html.index("<body>"):]
    assert body.index('id="verdict"') < body.index('<nav>') and 'class="verdict passed"' in body
    assert "Swing-up: success" in body and "does not (as in the paper&#x27;s Fig. 9)" in body
    assert "phi1 2e-06 rad" in body and "x 7.7e-05 m" in body and "7 m/s^2" in body  # errors with their units
    assert "total (after Python&#x27;s start-up and imports)" in body and "1.90 s" in body  # measured wall time, and what it leaves out
    # the final errors as an HTML table with units
    table = re.search(r'<h3>Final errors</h3><table class="result">(.*?)</table>', body).group(1)
    assert "<th>unit</th>" in table and "<td>rad/s</td>" in table and '<td class="num">-0.55</td>' in table
    failed = render_report(tmp_path, system=paper_pendulum(), summary=_run_summary(success=False))
    assert 'class="verdict failed"' in failed and "Swing-up: FAILED (diverged)" in failed


def test_figures_follow_the_papers_order(tmp_path):
    names = ["apparatus", "fig10_tracking", "gains", "fig9_open_vs_closed", "fig7_8_reference"]
    for n in names:
        Image.new("RGB", (40, 30), (200, 30, 30)).save(tmp_path / f"{n}.png")
    for images in (None, [f"{n}.png" for n in names]):  # found in the folder, or as the run wrote them
        html = render_report(tmp_path, summary={"case": "x"}, images=images)
        shown = re.findall(r'<img class="figure" alt="([^"]+)\.png"', html)
        assert shown[:3] == ["fig7_8_reference", "fig9_open_vs_closed", "fig10_tracking"], shown
    assert shown == ["fig7_8_reference", "fig9_open_vs_closed", "fig10_tracking", "apparatus", "gains"]  # then as written


def test_svg_shown_inline_and_pdf_linked(tmp_path):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(3, 2))
    FigureCanvasAgg(fig)
    fig.add_subplot().plot([0, 1], [0, 1])
    for name in ("fig9_open_vs_closed.svg", "fig9_open_vs_closed.pdf", "gains.pdf"):
        fig.savefig(tmp_path / name)
    html = render_report(tmp_path, summary={"case": "x"}, images=["fig9_open_vs_closed.svg", "fig9_open_vs_closed.pdf", "gains.pdf"])
    assert html.count('<img class="figure"') == 1 and "data:image/svg+xml;base64," in html  # one figure, two formats
    assert "(fig9_open_vs_closed.svg, fig9_open_vs_closed.pdf)" in html
    assert '<a href="gains.pdf">gains.pdf</a>' in html and "--format pdf,png" in html  # PDF only: linked, and how to see it


@pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed (apt-get install chromium)")
def test_robust_report_without_figures_shows_its_verdict_in_chromium(tmp_path, capsys):
    out = tmp_path / "robust"
    assert main(["robust", "--runs", "10", "--workers", "1", "--no-figures", "--out", str(out)]) == 0
    capsys.readouterr()
    shot, rects = _screenshot(out / "report.html", tmp_path)
    assert rects["figures"] == [] and rects["verdict"]["top"] < 200
    assert len(rects["tables"]) >= 3  # final-error quantiles, track use, the worst runs
    for region in [rects["verdict"], *rects["tables"]]:
        assert _ink(shot, region) > 0.01, region


@pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed (apt-get install chromium)")
def test_tune_report_renders_its_verdict_figures_and_table_in_chromium(tmp_path, capsys):
    cfg = tmp_path / "small.toml"
    cfg.write_text('preset = "paper"\n[tuning]\nn_trial = 8\nn_local = 1\nlocal_maxfev = 10\n', encoding="utf-8")
    out = tmp_path / "tuning"
    assert main(["tune", str(cfg), "--variant", "fixed-R", "--workers", "1", "--out", str(out), "--no-export"]) == 0
    capsys.readouterr()
    shot, rects = _screenshot(out / "report.html", tmp_path)
    assert rects["verdict"]["top"] < 200 and rects["figures"] and rects["tables"]
    assert all(rects["verdict"]["top"] < r["top"] for r in [*rects["figures"], *rects["tables"]])
    for region in [rects["verdict"], *rects["figures"], *rects["tables"]]:
        assert _ink(shot, region) > 0.01, region
