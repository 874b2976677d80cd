"""The README says what is true: its Python example runs as printed and its claim holds, its two
commands parse, its command table is the command line's, and its links lead to pages."""

from __future__ import annotations

import contextlib
import io
import re
import shlex
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")


def _block(begin: str, end: str) -> str:
    """The fenced block between the README's ``begin`` and ``end`` markers, without its fences."""
    inner = README.split(begin, 1)[1].split(end, 1)[0]
    return "\n".join(line for line in inner.strip().splitlines() if not line.startswith("```"))


def _python_blocks() -> list[str]:
    return re.findall(r"```python\n(.*?)```", README, flags=re.S)


def test_the_readme_is_short() -> None:
    assert len(README.splitlines()) <= 200


def test_the_library_example_runs_as_printed_and_the_smoother_beats_the_filter() -> None:
    (code,) = _python_blocks()
    assert len(code.strip().splitlines()) <= 20
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(code, "README.md", "exec"), {"__name__": "readme_example"})
    ate = {
        m.group(1): float(m.group(2))
        for m in re.finditer(r"^(\S+): ATE ([0-9.]+) m", out.getvalue(), flags=re.M)
    }
    assert set(ate) == {"ekf", "sam"}, out.getvalue()
    # what the README says under its table: with the range model right, SAM beats the EKF
    assert 0 < ate["sam"] < ate["ekf"], ate


def test_the_two_commands_parse_as_the_command_line_reads_them() -> None:
    from slamkit.cli import build_parser

    for begin, end in [
        ("<!-- main-command:begin -->", "<!-- main-command:end -->"),
        ("<!-- test-command:begin -->", "<!-- test-command:end -->"),
    ]:
        command = _block(begin, end)
        assert len(command.splitlines()) == 1, command  # .ci/run runs the line as it stands
        assert command.startswith("python3 -m venv .venv && .venv/bin/pip install -q -e ")
    main = _block("<!-- main-command:begin -->", "<!-- main-command:end -->")
    slamkit = main.rsplit("&& ", 1)[1]
    assert slamkit.startswith(".venv/bin/slamkit compare --dataset plaza1")
    args = build_parser().parse_args(shlex.split(slamkit)[1:])
    assert args.command == "compare" and args.dataset == "plaza1"
    test = _block("<!-- test-command:begin -->", "<!-- test-command:end -->")
    assert '".[test,distributed]"' in test and "-m pytest" in test


def test_the_command_table_is_the_command_lines() -> None:
    from slamkit.cli import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    commands = set(sub.choices)  # type: ignore[union-attr]
    table = set(re.findall(r"^\| `slamkit ([a-z-]+)", README, flags=re.M))
    assert table == commands


def test_every_link_of_the_readme_leads_to_a_file() -> None:
    links = re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", README)
    assert links
    for link in links:
        if "://" not in link:
            assert (ROOT / link).is_file(), link
