"""The manual (docs/) builds with warnings as errors, and its generated references say what the code
does: every key the scene parser accepts, every subcommand and option, every recording topic."""

import dataclasses
import importlib.util
import re
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from tsim.sim.scene import SCHEMA, SceneError, parse_scene

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The manual built from a copy of docs/ (so that the generated pages land in the copy), -W."""
    for module in ("sphinx", "myst_parser", "furo"):  # not a skip: the README's test command installs them
        if importlib.util.find_spec(module) is None:
            pytest.fail(f"{module} is missing: the docs extra: pip install -e '.[test,docs]'")
    tmp = tmp_path_factory.mktemp("manual")
    src = tmp / "docs"
    shutil.copytree(DOCS, src, ignore=shutil.ignore_patterns("_build", "_generated", "__pycache__"))
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "sphinx",
            "-W",
            "--keep-going",
            "-q",
            "-b",
            "html",
            str(src),
            str(tmp / "html"),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stdout + out.stderr
    return tmp


def _section(markdown: str, title: str) -> str:
    """The text of a generated page under the heading `## title`, up to the next one."""
    start = markdown.index(f"## {title}\n")
    end = markdown.find("\n## ", start + 1)
    return markdown[start : end if end >= 0 else None]


def _allowed(data: dict, where: str) -> list[str]:
    """The keys (or tables) the parser says it allows, from its message for an unknown one."""
    with pytest.raises(SceneError) as err:
        parse_scene(data)
    found = re.search(rf"{re.escape(where)}: unknown \w+; allowed \w+: (.*)$", str(err.value))
    assert found, str(err.value)
    return found.group(1).split(", ")


def _base() -> dict:
    return {
        "run": {"name": "docs", "duration": 1.0},
        "fluid": {"spacing": 0.1},
        "water": [{"min": [0, 0, 0], "max": [1, 1, 1]}],
    }


def test_every_accepted_key_has_a_unit_and_a_meaning() -> None:
    for table, schema in SCHEMA.items():
        fields = {f.name: f for f in dataclasses.fields(schema.cls)}
        for key in schema.keys:
            assert key in fields, f"[{table}] {key}: no field of {schema.cls.__name__} holds it"
            meta = fields[key].metadata
            assert meta.get("unit"), f"[{table}] {key}: no unit (use '-' for none)"
            assert meta.get("doc"), f"[{table}] {key}: no description"
            assert schema.keys[key].limits, f"[{table}] {key}: its check states no limits"
            if fields[key].default is None:
                assert meta.get("none"), (
                    f"[{table}] {key}: default None, but what leaving it out means is unsaid"
                )


def test_scene_reference_lists_every_key_the_parser_accepts(built: Path) -> None:
    page = (built / "docs" / "_generated" / "scene-reference.md").read_text()
    tables = _allowed({**_base(), "zz_unknown": {}}, "zz_unknown")
    assert tables == list(SCHEMA)
    for table in tables:
        data = _base()
        data[table] = [{"zz_unknown": 1}] if SCHEMA[table].array else {"zz_unknown": 1}
        where = f"{table}[0].zz_unknown" if SCHEMA[table].array else f"{table}.zz_unknown"
        keys = _allowed(data, where)
        title = f"`[[{table}]]`" if SCHEMA[table].array else f"`[{table}]`"
        rows = re.findall(r"^\| `([a-z0-9_]+)` \|", _section(page, title), flags=re.M)
        assert rows == keys, f"[{table}]: the reference lists {rows}, the parser accepts {keys}"
    html = (built / "html" / "scene-reference.html").read_text()
    assert "checkpoint_every" in html and "mesh_terms" in html


def test_command_reference_lists_every_subcommand_and_option(built: Path) -> None:
    import argparse

    from tsim.cli import build_parser

    page = (built / "docs" / "_generated" / "cli-reference.md").read_text()
    html = (built / "html" / "cli.html").read_text()
    (sub,) = [a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction)]
    assert {"record", "analyze", "view", "query", "compare", "simulate", "sweep"} <= set(sub.choices)
    for name, parser in sub.choices.items():
        section = _section(page, f"`tsim {name}`")
        assert f"tsim {name}" in html
        for action in parser._actions:
            for option in action.option_strings:
                if option not in ("-h", "--help"):
                    assert f"`{option}" in section or f", {option}" in section, f"tsim {name} {option}"


def test_recording_reference_lists_every_topic(built: Path) -> None:
    from tsim.record import topics

    page = (built / "docs" / "_generated" / "recording-reference.md").read_text()
    for topic in topics.ALL_TOPICS:
        assert f"| `{topic}` |" in page, topic
    for schema in ("tsim.FrameStats", "tsim.Checkpoint", "tsim.Forces", "tsim.LevelGauges"):
        assert f'"title": "{schema}"' in page


def test_getting_started_scenes_are_valid() -> None:
    # the page's TOML blocks are scenes a newcomer copies: each must parse as written
    text = (DOCS / "getting-started.md").read_text()
    blocks = re.findall(r"```toml\n(.*?)```", text, flags=re.S)
    assert len(blocks) >= 2
    for block in blocks:
        scene = parse_scene(tomllib.loads(block), base_dir=ROOT / "samples")
        assert scene.water


def test_pages_link_to_no_missing_picture() -> None:
    for page in DOCS.glob("*.md"):
        for target in re.findall(r"!\[[^\]]*\]\(([^)]+)\)", page.read_text()):
            assert (DOCS / target).is_file(), f"{page.name}: {target}"
    for target in re.findall(r"\]\((docs/[^)#]+)", (ROOT / "README.md").read_text()):
        assert (ROOT / target).is_file(), f"README.md: {target}"


def test_every_benchmark_figures_file_is_on_a_page() -> None:
    # docs/figures/*.md are written by the benchmarks' --markdown; one no page includes is lost
    included = set()
    for page in DOCS.glob("*.md"):
        included |= set(re.findall(r"```\{include\} (figures/[^\s`]+)", page.read_text()))
    for path in (DOCS / "figures").glob("*.md"):
        assert f"figures/{path.name}" in included, f"docs/figures/{path.name} is on no page"
