"""Every ``python ...`` command of the README and the docs (``docs/**/*.md``) checked against the
code, so that a renamed or removed setting fails here instead of for a user.

A command of a Hydra entry point (``train.py``, ``predict.py``, ``python -m ptnet.tasks.<task>``)
composes ``conf/<task>.yaml`` with its overrides; a sweep (``sweep.py``) parses its arguments
and composes train.py's config with the sweep's overrides and its own; the other command lines
(the synthetic town's benchmark, the AV2 export) parse their arguments. What the docs write as
a placeholder gets a stand-in: ``<AV2>`` inside a value becomes ``placeholder``, a placeholder
option of a config group (``data=<option>``) every option of the group; optional parts
(``[...]``), elisions (``...``) and free-standing placeholders (``<same overrides>``) are dropped.
Commands whose entry point itself is a placeholder are templates, listed in :data:`TEMPLATES`.
"""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra

from ptnet.data.sources.synthetic.__main__ import argument_parser as town_benchmark_parser
from ptnet.data.sources.synthetic.export_av2 import parse_settings
from ptnet.tasks.sweep import argument_parser as sweep_parser
from ptnet.tasks.sweep import sweep_overrides
from tests.conftest import CONF_DIR

ROOT = Path(__file__).resolve().parents[1]
DOCUMENTS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("**/*.md"))]

TEMPLATES = {"python sweep.py <name> [--quick] [overrides]"}
"""Documented command shapes whose entry point is a placeholder: nothing to compose."""

NOT_OURS = {"pytest"}
"""Modules run with ``python -m`` that are not this project's entry points."""

PLACEHOLDER = re.compile(r"<[^<>]+>")
STAND_IN = "<placeholder>"
"""What a placeholder inside a word becomes first (one word, even for ``<its run dir>``)."""
FREE_STANDING = re.compile(r"(?:(?<=\s)|^)(?:<[^<>]+>|\[[^\[\]]*\]|\.\.\.)(?=\s|$)")


def documented_commands(text: str) -> list[str]:
    """The ``python ...`` commands of a Markdown ``text``: lines of fenced code blocks (with
    their ``\\`` continuations, without their comments) and inline code spans (which may wrap
    over lines)."""
    commands, prose = [], []
    lines = iter(text.splitlines())
    in_block = False
    for line in lines:
        if line.lstrip().startswith("```"):
            in_block = not in_block
            continue
        if not in_block:
            prose.append(line)
            continue
        command = line.strip()
        if not command.startswith("python "):
            continue
        while command.split(" #")[0].rstrip().endswith("\\"):
            command = command.split(" #")[0].rstrip()[:-1] + " " + next(lines).strip()
        commands.append(re.sub(r"\s+#.*$", "", command))
    spans = re.findall(r"`(python [^`]+)`", "\n".join(prose))
    return commands + [" ".join(span.split()) for span in spans]


def all_documented_commands() -> list[tuple[str, str]]:
    """``(document name, command)`` for every document, each command once per document."""
    found = []
    for document in DOCUMENTS:
        for command in dict.fromkeys(documented_commands(document.read_text())):
            found.append((document.relative_to(ROOT).as_posix(), command))
    return found


def arguments(command: str) -> list[str]:
    """The command's words after ``python``, placeholders and optional parts handled as the
    module docstring says, comments dropped."""
    cleaned = PLACEHOLDER.sub(STAND_IN, FREE_STANDING.sub(" ", command))
    return shlex.split(cleaned, comments=True)[1:]


def group_options(group: str) -> list[str] | None:
    """The options of config group ``group`` (``conf/<group>/*.yaml``), None if not a group."""
    folder = ROOT / "conf" / group
    if not folder.is_dir():
        return None
    return sorted(p.stem for p in folder.glob("*.yaml"))


def override_variants(overrides: list[str]) -> list[list[str]]:
    """``overrides`` with placeholders filled in: one list per option of a group whose choice
    is a placeholder (all such groups varied together by index), stand-ins elsewhere."""
    variants = [[]]
    for override in overrides:
        key, _, value = override.partition("=")
        options = group_options(key) if PLACEHOLDER.fullmatch(value) else None
        if options:
            variants = [[*v, f"{key}={o}"] for v in variants for o in options]
        else:
            variants = [[*v, PLACEHOLDER.sub("placeholder", override)] for v in variants]
    return variants


def compose_task(config_name: str, overrides: list[str]) -> None:
    """Compose ``conf/<config_name>.yaml`` with ``overrides`` (raises on an unknown key)."""
    assert (ROOT / "conf" / f"{config_name}.yaml").exists(), f"no conf/{config_name}.yaml"
    for variant in override_variants(overrides):
        GlobalHydra.instance().clear()
        with initialize_config_dir(config_dir=CONF_DIR, version_base="1.3"):
            compose(config_name=config_name, overrides=variant, return_hydra_config=True)
    GlobalHydra.instance().clear()


def check_command(command: str) -> None:
    """Compose or parse ``command`` as the module docstring says; raises naming what fails."""
    words = arguments(command)
    assert words, f"no entry point left in {command!r}"
    if words[0] == "-m":
        module, rest = words[1], words[2:]
        if module in NOT_OURS:
            return
        if module == "ptnet.data.sources.synthetic":
            town_benchmark_parser().parse_args(rest)
        elif module == "ptnet.data.sources.synthetic.export_av2":
            parse_settings([PLACEHOLDER.sub("placeholder", w) for w in rest])
        elif module.startswith("ptnet.tasks."):
            compose_task(module.removeprefix("ptnet.tasks."), rest)
        else:
            raise AssertionError(f"no check for python -m {module}")
    elif words[0] in ("train.py", "predict.py"):
        compose_task(words[0].removesuffix(".py"), words[1:])
    elif words[0] == "sweep.py":
        args = sweep_parser().parse_intermixed_args(words[1:])
        compose_task("train", [*sweep_overrides(args.sweep, args.quick), *args.overrides])
    else:
        raise AssertionError(f"no check for python {words[0]}")


COMMANDS = all_documented_commands()


def test_the_documents_hold_commands_and_every_template_is_still_documented():
    assert len(COMMANDS) >= 30, COMMANDS
    templates = {command for _, command in COMMANDS if command in TEMPLATES}
    assert templates == TEMPLATES


@pytest.mark.parametrize(
    "document, command",
    [pair for pair in COMMANDS if pair[1] not in TEMPLATES],
    ids=[f"{d}: {c}" for d, c in COMMANDS if c not in TEMPLATES],
)
def test_a_documented_command_composes_or_parses(document, command):
    check_command(command)


@pytest.mark.parametrize(
    "command, wrong",
    [
        ("python train.py model.decoder.lookahed=5", "lookahed"),
        ("python -m ptnet.tasks.diagnose data=av2_sensr", "av2_sensr"),
        ("python sweep.py baselines model.temporal_mode=3", "temporal_mode"),
        ("python -m ptnet.data.sources.synthetic.export_av2 out=x scenarioz=10", "scenarioz"),
    ],
)
def test_a_renamed_setting_in_a_command_fails_naming_it(command, wrong):
    with pytest.raises(Exception, match=rf"{wrong}\b"):
        check_command(command)


def test_placeholders_get_stand_ins_and_optional_parts_are_dropped():
    assert arguments("python train.py <same overrides> hydra.run.dir=<its run dir> x=1") == [
        "train.py",
        "hydra.run.dir=<placeholder>",
        "x=1",
    ]
    assert arguments("python -m ptnet.tasks.preprocess data=<option> [data.key=...]") == [
        "-m",
        "ptnet.tasks.preprocess",
        "data=<placeholder>",
    ]
    variants = override_variants(["data=<option>", "data.root=<root>"])
    assert [v[0] for v in variants] == [f"data={o}" for o in group_options("data")]
    assert all(v[1] == "data.root=placeholder" for v in variants)
