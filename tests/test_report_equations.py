"""The model's equations in report.html: typeset with mathtext, one PNG per equation, LaTeX source kept."""

from __future__ import annotations

import base64
import html as html_lib
import io
import re

import casadi as ca
import pytest
from matplotlib.font_manager import FontProperties
from matplotlib.mathtext import MathTextParser
from PIL import Image

import swingup.models.symbolic_twin as latex_mod
from swingup.errors import ShapeError
from swingup.models import System, double_pendulum, paper_pendulum, triple_pendulum, with_speed_loop
from swingup.models.symbolic_twin import equation_lines
from swingup.viz import write_report
from swingup.viz.report import render_report

_EQ_IMG = re.compile(r'<img class="equation" alt="([^"]*)"[^>]*src="data:image/png;base64,([^"]+)"')


def _equation_images(text: str) -> list[tuple[str, Image.Image]]:
    out = []
    for alt, data in _EQ_IMG.findall(text):
        img = Image.open(io.BytesIO(base64.b64decode(data)))
        img.load()
        out.append((html_lib.unescape(alt), img))
    return out


def _oscillator() -> System:
    def rhs(x, u, p):
        return ca.vertcat(x[1], -p["k"] * x[0] - p["c"] * x[1] + u[0])

    return System.from_callable(rhs, states=["q", "dq"], inputs=["F"], params={"k": 4.0, "c": 0.1}, name="osc")


@pytest.mark.parametrize(("system", "count"), [(paper_pendulum(), 2), (double_pendulum(), 2 + 3 + 2 + 1), (triple_pendulum(), 13)])
def test_equation_lines_are_mathtext(system, count):
    lines = equation_lines(system)
    assert len(lines) == count
    parser = MathTextParser("path")
    for eq in lines:
        assert "\\begin" not in eq and "&" not in eq and "\\\\" not in eq and "$" not in eq
        for line in eq.split("\n"):
            width, height, *_ = parser.parse(f"${line}$", dpi=72, prop=FontProperties(size=12))
            assert width > 0 and height > 0
    assert lines[-1].startswith("\\dfrac{\\mathrm{d}}{\\mathrm{d}t}") and lines[-1].endswith("u\\right)")
    n = system.info["n_links"]
    assert sum(eq.startswith("M_{") and " = f_" in eq for eq in lines) == (n if n > 1 else 0)


def test_equation_lines_numeric_and_errors():
    num = equation_lines(double_pendulum(), numeric=True, digits=3)
    assert all(s not in "".join(num) for s in ("m_1", "L_1", "a_2", "J_1"))  # the parameters were substituted
    assert "9.81" in "".join(num)
    one = equation_lines(paper_pendulum(), per_line=1)
    assert one[0].count("\n") == 1  # forcing and damping on two lines
    with pytest.raises(ShapeError):
        equation_lines(_oscillator())
    with pytest.raises(ShapeError):
        equation_lines(paper_pendulum(), per_line=0)


def test_triple_report_one_image_per_equation(tmp_path):
    system = triple_pendulum()
    text = write_report(tmp_path, system=system).read_text(encoding="utf-8")
    images = _equation_images(text)
    lines = equation_lines(system)
    assert [alt for alt, _ in images] == [" ".join(eq.split()) for eq in lines]
    for _, img in images:
        assert img.format == "PNG" and img.mode == "RGBA" and img.width > 0 and img.height > 0
        assert img.getchannel("A").getextrema()[1] == 255  # ink on a transparent background
    f_rows = [img for alt, img in images if alt.startswith("f_")]
    m_rows = [img for alt, img in images if alt.startswith("M_{11} =")]
    assert len(f_rows) == 3 and all(img.height > 2 * m_rows[0].height for img in f_rows)  # broken into lines
    assert 'class="equation-text"' not in text
    # the LaTeX source is still there, collapsed, for copying
    assert "<details><summary>LaTeX source" in text
    assert "\\begin{align}" in text and "\\ddot{\\phi}_{3}" in text
    assert "<i>M</i><sub>ji</sub>" in text and "<th>parameter</th>" in text and "<td>d3</td>" in text


def test_speed_loop_model_shows_the_loop(tmp_path):
    text = render_report(tmp_path, system=with_speed_loop(paper_pendulum(), 0.01))
    alts = [alt for alt, _ in _equation_images(text)]
    assert len(alts) == len(equation_lines(paper_pendulum())) + 2
    assert any("v_{\\mathrm{sp}}" in a and "\\tau" in a for a in alts)
    assert "speed loop" in text and "<td>tau</td>" in text and "u_{\\mathrm{sp}}" in text


def test_user_plant_falls_back_to_the_casadi_expression(tmp_path):
    text = write_report(tmp_path, system=_oscillator()).read_text(encoding="utf-8")
    section = text[text.index('<section id="equations">') :]
    assert "<img" not in section and "<details>" not in section
    assert "not a member of the cart-pendulum family" in section and "CasADi" in section
    rhs = re.search(r'<pre class="rhs">(.*?)</pre>', section, re.DOTALL)
    assert rhs is not None
    body = html_lib.unescape(rhs.group(1))
    assert "state      (q, dq)" in body and "\ndq/dt = dq\n" in body  # in the names of the states
    ddq = body.splitlines()[-1]
    assert ddq.startswith("ddq/dt = ") and all(n in ddq for n in ("F", "k", "c", "q", "dq")) and "x_0" not in ddq
    assert "<td>k</td>" in section


def test_a_line_mathtext_cannot_typeset_is_shown_as_text(tmp_path, monkeypatch):
    good = "M_{11} = J_1"
    bad = "\\begin{bmatrix} a \\\\ b \\end{bmatrix} = \\unknowncommand{x}"

    def lines(system, **kwargs):
        return [good, bad, "x = 1\n\\qquad \\frac{a}{"]

    monkeypatch.setattr(latex_mod, "equation_lines", lines)
    text = render_report(tmp_path, system=triple_pendulum())
    assert [alt for alt, _ in _equation_images(text)] == [good]
    shown = [html_lib.unescape(t) for t in re.findall(r'<pre class="equation-text">(.*?)</pre>', text, re.DOTALL)]
    assert shown == [bad, "x = 1\n\\qquad \\frac{a}{"]
    assert "\\begin{align}" in text  # the LaTeX source is unaffected


def test_the_report_lists_what_each_state_and_input_is(tmp_path):
    def rhs(x, u, p):
        return ca.vertcat(x[1], -p["k"] * x[0] + u[0])

    plant = System.from_callable(
        rhs, states=["pos", "vel"], inputs=["F"], params={"k": 4.0}, units={"pos": "m", "F": "N"},
        symbols={"pos": "s", "vel": "\\frac{", "F": "F"}, labels={"pos": "mass position", "F": "spring force"},
    )
    text = render_report(tmp_path, system=plant)
    section = text[text.index('<section id="states">') : text.index('<section id="equations">')]
    rows = [[html_lib.unescape(re.sub(r"<[^>]+>", "", c)) for c in re.findall(r"<td>(.*?)</td>", r)]
            for r in re.findall(r"<tr>(<td>.*?)</tr>", section)]
    assert rows == [
        ["pos", "", "position", "m", "mass position", "-"],
        ["vel", "vel", "rate", "m/s", "vel", "pos"],  # a symbol mathtext cannot typeset: the name
        ["F", "", "N", "spring force"],
    ]
    alts = re.findall(r'<img class="symbol" alt="([^"]*)"', section)
    assert alts == ["s", "F"] and "<code>vel</code>" in section
