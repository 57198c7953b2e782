"""docs/cli.md lists what the command line has: every block of it holds the options of its
command's `--help` (tools/cli_reference.py writes them), and every command has a block."""

import importlib.util
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
OPTION = re.compile(r"(?<![\w-])--[a-z][a-z0-9-]*")


def _reference():
    spec = importlib.util.spec_from_file_location("cli_reference", ROOT / "tools" / "cli_reference.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_every_block_of_docs_cli_lists_the_options_of_its_command():
    ref = _reference()
    documented = ref.blocks(ref.DOC.read_text())
    assert len(documented) >= 15
    for command, text in documented.items():
        have, written = set(OPTION.findall(ref.help_text(command))), set(OPTION.findall(text))
        assert have == written, f"docs/cli.md, {command}: missing {sorted(have - written)}, gone {sorted(written - have)}"


def test_every_command_has_a_block():
    from companion.cli import SUBCOMMANDS

    documented = _reference().blocks((ROOT / "docs" / "cli.md").read_text())
    assert {"companion", "sitl serve"} <= set(documented)
    for name in SUBCOMMANDS:
        assert any(c == f"companion {name}" or c.startswith(f"companion {name} ") for c in documented), name


def test_a_wrong_name_lists_every_shipped_name_and_a_multibody_name_says_where_it_flies(capsys):
    from companion.cli import main

    assert main(["sim", "carrier-platfrom"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "did you mean 'carrier-platform'" in err
    for name in ("mission-ch3", "land-moving-deck", "carrier-platform,", "carrier-platform-ablation"):
        assert name in err, name
    assert main(["sim", "--vehicle", "no-such", "--in-process"]) == 2
    assert "hex550-tuned" in (err := capsys.readouterr().err) and err.rstrip().endswith("carrier-platform")
    assert main(["px4-params", "carrier-platform"]) == 2
    err = capsys.readouterr().err
    assert "a multibody vehicle" in err and "in-process only, by `companion sim`" in err


def test_help_lists_the_shipped_names():
    ref = _reference()
    sim = ref.help_text("companion sim")
    for name in ("carrier-platform-ablation", "rotor-failure", "hex550-tuned", "quad-x"):
        assert name in sim, name
    assert "tumble-starts" in ref.help_text("companion campaign")
    assert "land-on-target" in ref.help_text("companion run")
    assert "MAVLink or PX4's uXRCE-DDS" in ref.help_text("companion")
