"""The README is the manual: its quick start is what CI runs, and it names every command."""

from __future__ import annotations

import importlib.util

from tests.conftest import ROOT


def _readme_tools():
    spec = importlib.util.spec_from_file_location("readme_command", ROOT / ".ci" / "readme_command.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_quick_start_has_exactly_two_commands_and_ci_runs_the_second():
    cmds = _readme_tools().quick_start_commands((ROOT / "README.md").read_text())
    assert len(cmds) == 2
    assert cmds[0].startswith("pip install -e . && fiberslice plan fixtures/")
    assert cmds[1] == 'pip install -e ".[test]" && pytest -q'
    part = cmds[0].split("fiberslice plan ", 1)[1].split()[0]
    assert (ROOT / part).is_file()
    ci = (ROOT / ".ci" / "run").read_text()
    assert "readme_command.py test" in ci


def test_every_cli_command_and_option_is_documented():
    from cam.cli import build_parser

    readme = (ROOT / "README.md").read_text()
    parser = build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    for name, p in sub.choices.items():
        assert f"fiberslice {name}" in readme, name
        for action in p._actions:
            longs = [o for o in action.option_strings if o not in ("-h", "--help")]
            if longs:
                assert any(o in readme for o in longs), (name, longs)


def test_every_process_parameter_is_documented():
    from cam.process import load_process

    readme = (ROOT / "README.md").read_text()
    for section, keys in load_process(None).to_dict().items():
        for key in keys:
            assert f"`{section}.{key}`" in readme, f"{section}.{key}"


def test_every_shipped_profile_is_documented():
    from cam.process import profile_names

    readme = (ROOT / "README.md").read_text()
    for name in profile_names():
        assert f"`{name}`" in readme, name
