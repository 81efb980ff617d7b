"""The command line a researcher expects: --version, one-line help, every default shown."""

import argparse
import importlib
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

import aimem_marl
from experiments import cli

ROOT = Path(__file__).resolve().parent.parent


def test_version_is_single_sourced(capsys):
    assert cli.main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"aimem {aimem_marl.__version__}"
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert "version" not in project and "version" in project["dynamic"]
    citation = (ROOT / "CITATION.cff").read_text()
    assert re.search(rf"^version: {re.escape(aimem_marl.__version__)}$", citation, re.M)
    assert "MIT License" in (ROOT / "LICENSE").read_text()
    assert project["license"] == "MIT" and project["license-files"] == ["LICENSE"]


def test_top_level_help_lists_each_command_with_its_help(capsys):
    assert cli.main(["--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    for name, module in cli.SUBCOMMANDS.items():
        assert name in text
        help_text = importlib.import_module(module).HELP
        assert cli.help_line(module) == help_text
        assert " ".join(help_text.split()) in text, name


def test_unknown_command_exits_2(capsys):
    assert cli.main(["no-such-command"]) == 2
    assert "invalid choice" in capsys.readouterr().err


def test_no_command_prints_the_commands_and_one_error_line(capsys):
    assert cli.main([]) == 2
    out, err = capsys.readouterr()
    assert "reproduce" in out and "train" in out
    assert err.splitlines() == ["aimem: error: a command is required (one of those above)"]


@pytest.mark.parametrize("name", sorted(cli.SUBCOMMANDS))
def test_every_flag_shows_its_default(name):
    module = importlib.import_module(cli.SUBCOMMANDS[name])
    parser = argparse.ArgumentParser(prog=f"aimem {name}", formatter_class=cli.HelpFormatter)
    module.add_arguments(parser)
    cli.show_defaults(parser)
    formatter = parser._get_formatter()
    for action in parser._actions:
        if isinstance(action, argparse._HelpAction) or not action.option_strings:
            continue
        if action.required:
            continue
        text = formatter._expand_help(action) if action.help else ""
        assert "(default" in text, (name, action.option_strings, text)


def test_train_help_shows_the_step_budget():
    out = subprocess.run(
        [sys.executable, "-m", "experiments.cli", "train", "--help"],
        capture_output=True,
        text=True,
        cwd=ROOT,
        check=True,
    ).stdout
    assert "(default: 1000000)" in " ".join(out.split())


def test_benchmarl_trainer_without_the_extra_is_one_clear_line(tmp_path, monkeypatch, capsys):
    import importlib.util as util

    find_spec = util.find_spec
    monkeypatch.setattr(
        util, "find_spec", lambda name, *a: None if name == "benchmarl" else find_spec(name, *a)
    )
    argv = ["train", "--trainer", "benchmarl", "--algo", "mappo", "--out", str(tmp_path / "r")]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err == (
        "aimem train: error: --trainer benchmarl: BenchMARL is not installed; "
        "pip install -c constraints.txt '.[benchmarl]'"
    )
    assert not (tmp_path / "r").exists()
    # The controller says so before TorchRL's modules are imported.
    import aimem_marl
    from controllers import make_controller

    with pytest.raises(ValueError, match="--controller benchmarl: BenchMARL is not installed"):
        make_controller("benchmarl", aimem_marl.parallel_env(), seed=0, checkpoint=tmp_path)


def test_base_package_and_cli_never_import_the_extras():
    code = (
        "import sys, aimem_marl, aimem_marl.integrations, experiments.cli;"
        "from experiments.cli import main;"
        "main(['--help']);"
        "bad = [m for m in ('torch', 'torchrl', 'benchmarl') if m in sys.modules];"
        "assert not bad, bad"
    )
    subprocess.run([sys.executable, "-c", code], cwd=ROOT, check=True, capture_output=True)


def test_train_flags_carry_their_field_docstrings(capsys):
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["train", "--help"])
    assert exit_info.value.code == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "--update-threads UPDATE_THREADS Threads of the update: 2 runs the critic's" in text
    assert "(default: 2)" in text
    assert "--workers WORKERS Processes stepping the batched worlds" in text
    assert ":class:" not in text and "``" not in text
