"""The README is the user's manual and docs/ the reference: what they show must work and stay complete.

- the quick start is what CI runs;
- every ``fiberslice`` command the README shows parses with the real parser, names input files that exist
  and load, and the quick ones (slice, export, seed, fit) run to completion; plan, compare and study are run
  by tests/test_cli.py, test_compare.py and test_study.py on the same fixtures;
- docs/ names every command, option, process parameter and profile, its generated parameter table is up to
  date, mkdocs.yml lists every page, and the README's links into docs/ resolve.
"""

from __future__ import annotations

import importlib.util
import re
import shlex
import tomllib

import pytest

from tests.conftest import ROOT, run_cli

README = (ROOT / "README.md").read_text(encoding="utf-8")
DOCS = ROOT / "docs"
QUICK = {"slice", "export", "seed", "fit"}  # a few seconds each: run for real


def _readme_tools():
    spec = importlib.util.spec_from_file_location("readme_command", ROOT / ".ci" / "readme_command.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _fenced(text: str, langs=("sh", "bash", "console", "")) -> list[str]:
    blocks = re.findall(r"^```(\w*)\n(.*?)^```", text, re.S | re.M)
    return [body for lang, body in blocks if lang in langs]


def readme_commands(text: str = README) -> list[str]:
    """Every ``fiberslice …`` line of the shell blocks of ``text`` (comments stripped; synopses skipped)."""
    cmds = []
    for block in _fenced(text):
        for line in block.splitlines():
            line = line.strip()
            if line.startswith("fiberslice ") and not re.search(r"\s\[|PART|\.\.\.", line):
                cmds.append(" ".join(shlex.split(line, comments=True)))
    return cmds


def _parse(cmd: str):
    from cam.cli import build_parser

    try:
        return build_parser().parse_args(shlex.split(cmd)[1:])
    except SystemExit as exit_:  # argparse's way of saying no
        raise AssertionError(f"README command does not parse: {cmd}") from exit_


def test_quick_start_has_exactly_two_commands_and_ci_runs_the_second():
    cmds = _readme_tools().quick_start_commands(README)
    assert len(cmds) == 2
    assert cmds[0] == "pip install -e . && fiberslice plan fixtures/mbb/too.npz"
    assert cmds[1] == 'pip install -e ".[test]" && pytest -q'
    part = cmds[0].split("fiberslice plan ", 1)[1].split()[0]
    assert (ROOT / part).is_file()
    ci = (ROOT / ".ci" / "run").read_text()
    assert "readme_command.py test" in ci
    assert "mkdocs build --strict" in ci


def test_readme_is_a_short_manual():
    assert len(README.splitlines()) <= 400


def test_readme_shows_every_command():
    from cam.cli import build_parser

    sub = next(a for a in build_parser()._actions if a.__class__.__name__ == "_SubParsersAction")
    shown = {c.split()[1] for c in readme_commands()}
    for name in sub.choices:
        assert f"fiberslice {name}" in README, name
        assert name in shown, f"the README shows no `fiberslice {name}` command"


@pytest.mark.parametrize("cmd", readme_commands())
def test_readme_command_parses_and_its_inputs_load(cmd):
    from cam.process import load_process
    from geometry.field import load_field
    from geometry.family_file import read_families
    from geometry.parts import load_part

    args = _parse(cmd)
    if args.command == "view":  # its input is a plan's output, made by the commands before it
        assert args.input.startswith("out/"), cmd
        return
    if args.command == "fit":
        read_families(ROOT / args.families)
        if args.part:
            load_part(ROOT / args.part)
    else:
        load_part(ROOT / args.part, getattr(args, "too_threshold", 0.5))
    field = getattr(args, "field", None)
    if field and field != "contour":
        load_field(ROOT / field)
    if getattr(args, "config", None):
        load_process(ROOT / args.config if (ROOT / args.config).is_file() else args.config)


@pytest.mark.parametrize("cmd", [c for c in readme_commands() if c.split()[1] in QUICK])
def test_quick_readme_command_runs(cmd, tmp_path):
    (tmp_path / "fixtures").symlink_to(ROOT / "fixtures")
    proc = run_cli(*shlex.split(cmd)[1:], cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    args = _parse(cmd)
    for out in (getattr(args, "output", None), getattr(args, "report", None), getattr(args, "preview", None)):
        if out:
            assert (tmp_path / out).is_file(), out


def docs_commands() -> list[str]:
    return sorted({c for page in sorted(DOCS.rglob("*.md")) for c in readme_commands(page.read_text(encoding="utf-8"))})


@pytest.mark.parametrize("cmd", docs_commands())
def test_docs_command_parses_and_names_existing_files(cmd):
    args = _parse(cmd)
    for name in ("part", "families", "field", "config"):
        value = getattr(args, name, None)
        if value and ("/" in value or "." in value):
            assert (ROOT / value).is_file(), (cmd, value)


def test_readme_toml_example_is_a_valid_profile(tmp_path):
    from cam.process import load_process

    (toml,) = re.findall(r"^```toml\n(.*?)^```", README, re.S | re.M)
    tomllib.loads(toml)
    path = tmp_path / "mine.toml"
    path.write_text(toml)
    load_process(path)


def test_every_cli_command_and_option_is_documented():
    from cam.cli import build_parser

    commands = (DOCS / "commands.md").read_text(encoding="utf-8")
    parser = build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    for name, p in sub.choices.items():
        assert f"fiberslice {name}" in commands, name
        for action in p._actions:
            longs = [o for o in action.option_strings if o not in ("-h", "--help")]
            if longs:
                assert any(o in commands for o in longs), (name, longs)


def test_every_process_parameter_is_documented_and_the_table_is_current():
    from cam.process import load_process, parameter_table

    page = (DOCS / "process-parameters.md").read_text(encoding="utf-8")
    for section, keys in load_process(None).to_dict().items():
        for key in keys:
            assert f"`{section}.{key}`" in page, f"{section}.{key}"
    rows = "\n".join(f"| `{k}` | `{d}` | {u} | {m} |" for k, d, u, m in parameter_table())
    assert rows in page, "docs/process-parameters.md is stale: run python tools/write_measured.py params"


def test_every_shipped_profile_is_documented():
    from cam.process import profile_names

    page = (DOCS / "process-parameters.md").read_text(encoding="utf-8")
    for name in profile_names():
        assert f"`{name}`" in README, name
        assert f"`{name}`" in page, name


def test_mkdocs_nav_lists_every_page():
    nav = re.findall(r":\s*(\S+\.md)\s*$", (ROOT / "mkdocs.yml").read_text(encoding="utf-8"), re.M)
    pages = sorted(p.relative_to(DOCS).as_posix() for p in DOCS.rglob("*.md"))
    assert sorted(nav) == pages


def test_readme_links_into_docs_resolve():
    for target in re.findall(r"\]\((docs/[^)#\s]+)(?:#[^)]*)?\)", README):
        assert (ROOT / target).exists(), target
    for target, anchor in re.findall(r"\]\((docs/[^)#\s]+\.md)#([^)]+)\)", README):
        headings = re.findall(r"^#+ (.+)$", (ROOT / target).read_text(encoding="utf-8"), re.M)
        slugs = {re.sub(r"[\s]+", "-", re.sub(r"[^\w\s-]", "", h).strip().lower()) for h in headings}
        assert anchor in slugs, (target, anchor)


def test_measured_pages_are_the_generators():
    mod = importlib.import_module("tools.write_measured")
    pages = {p.stem for p in (DOCS / "measured").glob("*.md")} - {"index"}
    assert pages == set(mod.PAGES)
    for name in pages:
        text = (DOCS / "measured" / f"{name}.md").read_text(encoding="utf-8")
        assert mod.MARK.format(name=name) in text, name
