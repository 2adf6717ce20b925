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
    pngs = sorted(out.glob("*.png"))
    assert info["n"] == len(pngs) >= 3
    assert len(info["eq_widths"]) == len(equation_lines(paper_pendulum())) and all(w > 0 for w in info["eq_widths"])
    assert all(w > 0 for w in info["widths"])
    assert np.all(np.array(info["widths"]) == [Image.open(p).size[0] for p in pngs])
