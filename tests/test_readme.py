"""The README's and the docs' snippets work as written.

- every ```python block of README.md runs, in a fresh interpreter (MUJOCO_GL=egl) in an empty temporary folder;
- every ```python block of docs/*.md compiles, and runs (from the repository root, as the docs' relative paths
  assume) unless ``NEEDS`` below names what it needs that a test run does not have;
- every ``simval`` command line of README and docs (in a non-Python block) names a command that accepts ``--help``
  and whose help lists each ``--flag`` the line uses; the README's Commands block lists every command and
  benchmark the CLI has, and only those; the README's ``make`` targets exist.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from simval.cli import build_parser, main
from simval.commands.bench import BENCH_MODULES

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = sorted((ROOT / "docs").glob("*.md"))
FENCE = re.compile(r"^```(\w*)[ \t]*\n(.*?)^```", re.M | re.S)
FLAG = re.compile(r"(?<![\w-])--[a-z][a-z0-9-]*")
SNIPPET_TIMEOUT = 120  # s; each snippet takes a few seconds (most of it importing torch and mujoco)

# (file, index of its python block) -> why the block only compiles
NEEDS = {
    ("datasets.md", 0): "needs a generated dataset in data/train_default (`simval generate`; data/ is not committed)",
}


def blocks(path: Path, lang: str | None = None) -> list[tuple[int, str, str]]:
    """(line number, language, code) of every fenced block of a Markdown file (of one language if given)."""
    text = path.read_text()
    out = []
    for m in FENCE.finditer(text):
        if lang is None or m.group(1) == lang:
            out.append((text.count("\n", 0, m.start()) + 1, m.group(1), m.group(2)))
    return out


def run_snippet(code: str, cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "MUJOCO_GL": "egl", "PYTHONPATH": str(ROOT)}
    return subprocess.run(
        [sys.executable, "-c", code], cwd=cwd, env=env, capture_output=True, text=True, timeout=SNIPPET_TIMEOUT
    )


README_PY = [(line, code) for line, _, code in blocks(README, "python")]
DOCS_PY = [(p.name, i, line, code) for p in DOCS for i, (line, _, code) in enumerate(blocks(p, "python"))]


def test_readme_has_python_blocks():
    assert README_PY, "README.md has no ```python block"


@pytest.mark.parametrize(("line", "code"), README_PY, ids=[f"README.md:{line}" for line, _ in README_PY])
def test_readme_python_block_runs(line, code, tmp_path):
    res = run_snippet(code, tmp_path)
    assert res.returncode == 0, f"README.md block at line {line} failed:\n{res.stderr[-3000:]}"


@pytest.mark.parametrize(("name", "index", "line", "code"), DOCS_PY, ids=[f"{n}:{line}" for n, _, line, _ in DOCS_PY])
def test_docs_python_block(name, index, line, code):
    compile(code, f"docs/{name}:{line}", "exec")
    if (name, index) in NEEDS:
        pytest.skip(f"docs/{name} block at line {line} compiles; running it {NEEDS[name, index]}")
    res = run_snippet(code, ROOT)
    assert res.returncode == 0, f"docs/{name} block at line {line} failed:\n{res.stderr[-3000:]}"


def test_needs_name_existing_blocks():
    have = {(n, i) for n, i, _, _ in DOCS_PY}
    assert set(NEEDS) <= have, f"NEEDS names blocks that no longer exist: {sorted(set(NEEDS) - have)}"


# ---------------------------------------------------------------------------------------------------------------------
# command lines


def command_lines(path: Path) -> list[tuple[int, str]]:
    """(line number, text) of every ``simval ...`` command of the non-Python blocks, continuation lines joined
    (a following line that starts with spaces and then ``[`` or ``--``, or after a trailing backslash)."""
    out: list[tuple[int, str]] = []
    for start, lang, code in blocks(path):
        if lang == "python":
            continue
        current = None
        for k, raw in enumerate(code.splitlines()):
            text = raw.split("  #")[0].rstrip()
            stripped = text.strip()
            continues = current is not None and (
                out[current][1].endswith("\\") or (raw[:1].isspace() and stripped[:1] in ("[", "-"))
            )
            if stripped.startswith("simval "):
                out.append((start + 1 + k, stripped))
                current = len(out) - 1
            elif continues:
                line, prev = out[current]
                out[current] = (line, prev.rstrip("\\").rstrip() + " " + stripped)
            elif stripped and not raw[:1].isspace():
                current = None
    return out


def command_words(line: str) -> list[str]:
    """The subcommand path of a command line: the words after ``simval`` up to the first option, placeholder or
    bracket (``simval bench tracker --json X`` -> ['bench', 'tracker'], ``simval run [SCENARIO]`` -> ['run'])."""
    words = []
    for tok in line.split()[1:]:
        if tok.startswith(("-", "[")) or tok.isupper() or "/" in tok or "." in tok:
            break
        words.append(tok)
    return words


def help_text(words: list[str], capsys) -> str:
    with pytest.raises(SystemExit) as exc:
        main([*words, "--help"])
    out = capsys.readouterr().out
    assert exc.value.code == 0, f"`simval {' '.join(words)} --help` exited {exc.value.code}"
    return out


DOC_COMMANDS = [(p, line, text) for p in [README, *DOCS] for line, text in command_lines(p)]


def test_readme_lists_commands():
    assert any(command_words(t)[:1] == ["run"] for p, _, t in DOC_COMMANDS if p == README)


@pytest.mark.parametrize(
    ("path", "line", "text"), DOC_COMMANDS, ids=[f"{p.name}:{line}" for p, line, _ in DOC_COMMANDS]
)
def test_documented_command_accepts_help_and_flags(path, line, text, capsys):
    words = command_words(text)
    assert words, f"{path.name}:{line}: no command in {text!r}"
    if words == ["bench"]:  # the README's `simval bench NAME [--json PATH]`: flags every benchmark takes
        words = ["bench", BENCH_MODULES[0].NAME]
    shown = help_text(words, capsys)
    missing = [f for f in FLAG.findall(text) if f not in FLAG.findall(shown)]
    assert not missing, f"{path.name}:{line}: `simval {' '.join(words)} --help` does not list {missing}"


def readme_commands_block() -> str:
    text = README.read_text()
    section = text[text.index("## Commands") :]
    return FENCE.search(section).group(2)


def test_readme_commands_block_covers_the_cli(capsys):
    block = readme_commands_block()
    entries = re.split(r"^(?=simval )", block, flags=re.M)
    documented = {" ".join(command_words(e.splitlines()[0])[:1]) for e in entries if e.startswith("simval ")}
    cli = set(build_parser()._subparsers._group_actions[0].choices)
    assert documented == cli, (
        f"README Commands block: missing {sorted(cli - documented)}, extra {sorted(documented - cli)}"
    )
    bench = next(e for e in entries if e.startswith("simval bench "))
    first, *rest = bench.splitlines()
    desc = " ".join([re.split(r"\s{3,}", first, maxsplit=1)[1], *rest])  # the names, after the usage column
    names = set(re.findall(r"[a-z][a-z0-9-]*", desc))
    registered = {m.NAME for m in BENCH_MODULES}
    assert names == registered, (
        f"README `simval bench` names: missing {sorted(registered - names)}, extra {sorted(names - registered)}"
    )
    for name in sorted(names):
        help_text(["bench", name], capsys)


def test_console_script_runs():
    exe = Path(sys.executable).with_name("simval")
    if not exe.is_file():
        pytest.skip(f"no `simval` console script beside {sys.executable} (package not installed)")
    res = subprocess.run([str(exe), "--help"], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0 and "run" in res.stdout, res.stderr


def test_readme_make_targets_exist():
    targets = []
    for _, _, code in blocks(README):
        targets += re.findall(r"^make (\w+)", code, flags=re.M)
    assert targets, "README.md shows no make command"
    for t in targets:
        res = subprocess.run(["make", "-n", t], cwd=ROOT, capture_output=True, text=True, timeout=30)
        assert res.returncode == 0, f"`make {t}` (README): {res.stderr}"
