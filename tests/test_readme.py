"""README.md's commands and links, as a newcomer copies them.

Every ``blender --command caustic_volumes SUB …`` synopsis in a ``sh`` block must parse: its
required part as written, every bracketed option it lists (each listed choice of an ``a|b|c``
value) added to it, and every option name known to that subcommand. Every ``./dev WORD`` names a
command of ``./dev`` (and ``./dev bench PART`` a part of bench/run.py), every script path exists,
and every relative link (with its ``#anchor``) points at a file and heading that are there.
That the commands also *run* is checked where they are features: tests/test_demo.py (``./dev
demo``), tests/test_extension_package.py (the extension build), tests/test_entry_points.py and
the CLI tests (bake, render, link, report), tests/test_dask_bake.py (the farm script).
"""

import re
import shlex

import pytest

from conftest import HAS_BPY, REPO_ROOT

README = REPO_ROOT / "README.md"
CLI = "blender --command caustic_volumes "
# What the README's placeholders stand for in a command line that must parse.
PLACEHOLDERS = {"SCENE.blend": "scene.blend", "DIR": "out", "NAME": "Name", "NAME,NAME": "A,B", "X": "1.5",
                "K": "2", "N": "2", "S_MIN": "0.6", "STAGE,…": "all", "K_A": "0.5", "S": "0.05", "G": "0.5",
                "W": "64", "H": "48", "F": "1", "SECONDS": "60", "PX": "128", "REL_L1": "0.01",
                "OUT.blend": "out.blend", "R,G,B": "0.45,0.07,0.02", "M": "0.1"}


def sh_commands():
    """Each command of the README's ``sh`` blocks: continuation lines joined, comments dropped."""
    commands, block = [], None
    for line in README.read_text(encoding="utf-8").splitlines():
        stripped = line.strip()
        if stripped.startswith("```"):
            block = [] if block is None and stripped == "```sh" else None
            continue
        if block is None:
            continue
        text = stripped.split("  #", 1)[0].rstrip() if not stripped.startswith("#") else ""
        if commands and commands[-1].endswith("\\"):
            commands[-1] = commands[-1][:-1].rstrip() + " " + text
        elif text:
            commands.append(text)
    return commands


def cli_synopses():
    return [c[len(CLI):] for c in sh_commands() if c.startswith(CLI)]


def fill(words):
    """The README's placeholders replaced by sample values (``1-48`` and the like stay)."""
    return [PLACEHOLDERS.get(word, word) for word in words]


def split_synopsis(synopsis):
    """(required words, [bracketed option groups as word lists]) of one synopsis line."""
    groups = re.findall(r"\[([^\[\]]+)\]", synopsis)
    required = re.sub(r"\s*\[[^\[\]]+\]", "", synopsis)
    return shlex.split(required), [group.split() for group in groups]


def test_the_readme_shows_every_subcommand():
    assert {s.split()[0] for s in cli_synopses()} >= {"bake", "render", "link", "unlink", "report"}


@pytest.mark.blender
@pytest.mark.skipif(not HAS_BPY, reason="the command line's parser needs bpy")
@pytest.mark.parametrize("synopsis", cli_synopses(), ids=lambda s: s.split()[0])
def test_each_synopsis_parses_as_written(synopsis):
    from addon.commands.cli import build_parser

    parser = build_parser()
    required, groups = split_synopsis(synopsis)
    base = fill(required)
    parser.parse_args(base)  # the required part alone is a whole command
    sub = parser._subparsers._group_actions[0].choices[required[0]]
    known = set(sub._option_string_actions)
    for group in groups:
        for word in group:
            for option in re.findall(r"--[a-z0-9][a-z0-9-]*", word):
                assert option in known, f"README: `{required[0]} {option}` is not an option of {required[0]}"
        choice_words = [w for w in group if "|" in w and not w.startswith("--")]
        if choice_words:  # [--option a|b|c]: each value (placeholders filled)
            for value in fill(choice_words[0].split("|")):
                parser.parse_args([*base, group[0], value])
        elif "|" in group[0]:  # [--a|--b]: each alone
            for option in group[0].split("|"):
                parser.parse_args([*base, option])
        else:
            parser.parse_args([*base, *fill(group)])


def dev_commands():
    text = (REPO_ROOT / "dev").read_text(encoding="utf-8")
    case = text[text.index('case "${1:-}" in'):]
    return set(re.findall(r"^\s+([a-z]+)\)", case, flags=re.M))


def test_every_dev_command_and_bench_part_exists():
    commands = [c for c in sh_commands() if c.startswith("./dev")]
    assert commands, "the README shows ./dev"
    bench = (REPO_ROOT / "bench" / "run.py").read_text(encoding="utf-8")
    parts = set(re.findall(r'"([a-z]+)"', bench[bench.index("PARTS = ("):bench.index(")", bench.index("PARTS = ("))]))
    for command in commands:
        words = command.split()
        assert words[1] in dev_commands(), f"README: ./dev {words[1]} is not a command of ./dev"
        if words[1] == "bench" and len(words) > 2 and not words[2].startswith("-"):
            assert words[2] in parts | {"all"}, f"README: ./dev bench {words[2]} is not a part of bench/run.py"
        for word in words[2:]:
            if "/" in word and not word.startswith("-"):
                assert (REPO_ROOT / word).exists(), f"README: {word} does not exist"
    listed = re.search(r"one part: ([a-z|]+)", README.read_text(encoding="utf-8"))
    assert listed and set(listed.group(1).split("|")) <= parts


def test_every_script_the_readme_runs_exists():
    for command in sh_commands() + re.findall(r"`([^`]*(?:\.py)[^`]*)`", README.read_text(encoding="utf-8")):
        for word in command.split():
            if word.endswith(".py") and "/" in word and not word.startswith(("http", ".venv/lib")):
                assert (REPO_ROOT / word).is_file(), f"README: {word} does not exist"


def anchors(path):
    """GitHub's anchors of a Markdown file's headings."""
    found = set()
    for line in path.read_text(encoding="utf-8").splitlines():
        if line.startswith("#"):
            title = line.lstrip("#").strip().lower()
            found.add(re.sub(r"[^\w\- ]", "", title).replace(" ", "-"))
    return found


def test_every_relative_link_and_anchor_resolves():
    text = README.read_text(encoding="utf-8")
    links = re.findall(r"\]\(([^)\s]+)\)", text)
    assert links
    for link in links:
        if link.startswith(("http://", "https://", "mailto:")):
            continue
        target, _, anchor = link.partition("#")
        path = README if not target else REPO_ROOT / target
        assert path.exists(), f"README links to {target}, which does not exist"
        if anchor and path.suffix == ".md":
            assert anchor in anchors(path), f"README links to {link}: no such heading in {path.name}"
