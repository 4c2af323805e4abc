"""One vocabulary (docs/cli.md): every command's --help says it, the old spellings still work with a
one-line note, the README's commands of 6b60c88 still parse, tables are never cut, and --help
loads no heavy module."""

from __future__ import annotations

import importlib
import io
import shlex
import subprocess
import sys
import textwrap
from pathlib import Path

import click
import cv2
import numpy as np
import pytest
from rich.console import Console

from epipolar.cli import REGISTRY, cli, main
from epipolar.cli._common import FILE_WIDTH, ParsedType, Table, console
from epipolar.cli._vocabulary import Command
from epipolar.core.camera import ImageSize
from epipolar.io.camera_file import save_camera
from epipolar.io.rig_file import save_rig
from epipolar.synth.cameras import demo_rig
from epipolar.synth.drive import render_drive

ROOT = Path(__file__).resolve().parents[1]

#: Commands that write nothing (they print their result).
PRINT_ONLY = {"eval-disparity", "track-pick"}


def _commands() -> dict[str, click.Command]:
    ctx = click.Context(cli, info_name="epipolar")
    out = {}
    for name in cli.list_commands(ctx):
        command = cli.get_command(ctx, name)
        assert command is not None, name
        if isinstance(command, click.Group):
            sub_ctx = click.Context(command, info_name=name, parent=ctx)
            for sub in command.list_commands(sub_ctx):
                out[f"{name} {sub}"] = command.get_command(sub_ctx, sub)
        else:
            out[name] = command
    return out


COMMANDS = _commands()


def _options(command: click.Command) -> dict[str, click.Option]:
    return {o: p for p in command.params if isinstance(p, click.Option) and not p.hidden for o in p.opts}


# --- the registry --------------------------------------------------------------------------------------
def test_the_registry_holds_every_command_with_its_own_first_line():
    listed = {}
    for name, (module_name, attribute, short) in REGISTRY.items():
        module = importlib.import_module(f"epipolar.cli.{module_name}")
        command = getattr(module, attribute)
        assert command.name == name or (name == "batch" and command.name == "batch"), name
        assert short == (command.help or "").split("\n\n")[0].replace("\n", " "), name
        listed[name] = command
    for path in (ROOT / "src" / "epipolar" / "cli").glob("[!_]*.py"):
        for command in getattr(importlib.import_module(f"epipolar.cli.{path.stem}"), "COMMANDS", ()):
            assert listed.get(command.name) is command, f"{path.name}: {command.name} is not in cli.REGISTRY"


# --- one vocabulary, read from every command's help ---------------------------------------------------
@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_every_command_speaks_the_vocabulary(name, capsys):
    command = COMMANDS[name]
    opts = _options(command)
    assert opts.get("-q") is opts.get("--quiet") is not None and opts["-q"].is_flag, f"{name}: no -q/--quiet"
    assert opts.get("-v") is opts.get("--verbose") is not None, f"{name}: no -v/--verbose"
    if name not in PRINT_ONLY:
        assert opts.get("-o") is opts.get("--output") is not None, f"{name}: its output is not -o/--output"
    assert "--out" not in opts and "--split" not in opts, f"{name}: an old spelling is shown in --help"
    if "--json" in opts:
        assert opts["--json"].is_flag and opts["--json"].name == "as_json"
    if "--sbs" in opts:
        assert opts["--sbs"].is_flag, f"{name}: --sbs is a flag; the source is an input"
    if "--camera" in opts:  # a camera file, nothing else
        assert isinstance(opts["--camera"].type, click.Path) and not opts["--camera"].multiple, name
    if "--every" in opts:  # a stride
        assert isinstance(opts["--every"].type, click.IntRange), name
    if "--interval" in opts:  # a period
        assert isinstance(opts["--interval"].type, ParsedType) and opts["--interval"].type.name == "TIME", name
    for side in ("--left", "--right"):  # camera names of an array, never a source
        if side in opts:
            assert opts[side].metavar == "NAME", f"{name}: {side} takes a source; sources are positional"
    assert main([*name.split(), "--help"]) == 0
    text = capsys.readouterr().out
    assert "-q, --quiet" in text and "-v, --verbose" in text
    if name not in PRINT_ONLY:
        assert "-o, --output" in text


def test_the_group_lists_every_command_without_loading_them():
    done = subprocess.run([sys.executable, "-c", textwrap.dedent("""
        import sys
        from epipolar.cli import main
        main(["--help"])
        loaded = [m for m in sys.modules if m.startswith("epipolar.cli.") and not m.split(".")[-1].startswith("_")]
        print("LOADED", loaded)
    """)], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert done.returncode == 0, done.stderr
    assert "LOADED []" in done.stdout
    for name in REGISTRY:
        assert f"  {name} " in done.stdout


def test_help_loads_no_heavy_module():
    """``epipolar --help`` and every ``epipolar CMD --help``: no SciPy, matplotlib, Dask or aiohttp."""
    argvs = [["--help"]] + [[*name.split(), "--help"] for name in sorted(COMMANDS)]
    done = subprocess.run([sys.executable, "-c", textwrap.dedent(f"""
        import contextlib, io, sys
        from epipolar.cli import main
        with contextlib.redirect_stdout(io.StringIO()):
            for argv in {argvs!r}:
                assert main(argv) == 0, argv
        print(",".join(m for m in ("scipy", "matplotlib", "dask", "distributed", "aiohttp") if m in sys.modules))
    """)], capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.strip() == ""


# --- old spellings ---------------------------------------------------------------------------------------
def _parsed(line: str) -> dict:
    """What click makes of a command line (the values as given, before conversion)."""
    words = shlex.split(line)
    assert words[0] == "epipolar"
    words = words[1:]
    name = words.pop(0)
    if name == "batch":
        name += " " + words.pop(0)
    command = COMMANDS[name]
    args = command.rewrite(words) if isinstance(command, Command) else words
    ctx = click.Context(command, info_name=name)
    opts, rest, _ = command.make_parser(ctx).parse_args(args)
    assert rest == [], f"{line}: left over {rest}"
    return {k: tuple(v) if isinstance(v, list) else v for k, v in opts.items()}


#: Old spelling -> today's, the same values after parsing (docs/cli.md, "Old spellings").
OLD_AND_NEW = [
    ("epipolar depth --rig r.json l.png r.png --out o/", "epipolar depth --rig r.json l.png r.png -o o/"),
    ("epipolar depth --rig r.json pair.png --split sbs -o o/", "epipolar depth --rig r.json --sbs pair.png -o o/"),
    ("epipolar rectify --rig r.json pair.png --split=sbs --out o/", "epipolar rectify --rig r.json pair.png --sbs -o o/"),
    ("epipolar check --rig r.json pair.png --split sbs --fix --out f.json",
     "epipolar check --rig r.json --sbs pair.png --fix -o f.json"),
    ("epipolar run --rig r.json --left 0 --right 1 --out d.txt --every 0.5s",
     "epipolar run --rig r.json 0 1 -o d.txt --interval 0.5s"),
    ("epipolar run --rig r.json --right 1 --left 0 --out=d.txt --every=200ms",
     "epipolar run --rig r.json 0 1 --output d.txt --interval 200ms"),
    ("epipolar run --rig r.json --sbs 0 --out d.txt", "epipolar run --rig r.json --sbs 0 -o d.txt"),
    ("epipolar run --rig r.json --sbs=0 --out d.txt", "epipolar run --rig r.json --sbs 0 -o d.txt"),
    ("epipolar track --rig r.json --left l.mp4 --right r.mp4 --out t.csv", "epipolar track --rig r.json l.mp4 r.mp4 -o t.csv"),
    ("epipolar pose --rig r.json --left l/ --right r/ --markers DICT_4X4_50 --marker-size 5cm --out p.csv",
     "epipolar pose --rig r.json l/ r/ --markers DICT_4X4_50 --marker-size 5cm -o p.csv"),
    ("epipolar batch depth --rig r.json --left l/ --right r/ --out o/", "epipolar batch depth --rig r.json l/ r/ -o o/"),
    ("epipolar batch check --rig r.json --sbs v.mp4 --out o/", "epipolar batch check --rig r.json --sbs v.mp4 -o o/"),
    ("epipolar batch track --rig r.json --left l/ --right r/ --out o/", "epipolar batch track --rig r.json l/ r/ -o o/"),
    ("epipolar capture --board chessboard:9x6:25mm --camera 0 -o s/", "epipolar capture --board chessboard:9x6:25mm 0 -o s/"),
    ("epipolar capture --board chessboard:9x6:25mm --left 0 --right 1 -o s/",
     "epipolar capture --board chessboard:9x6:25mm 0 1 -o s/"),
    ("epipolar diff a.json r.json --camera left --plot d.png", "epipolar diff a.json r.json --side left -o d.png"),
    ("epipolar demo --out d/", "epipolar demo -o d/"),
    ("epipolar render --board chessboard:9x6:25mm --out d/", "epipolar render --board chessboard:9x6:25mm -o d/"),
    ("epipolar undistort --camera c.json a.png --out d/", "epipolar undistort --camera c.json a.png -o d/"),
]


@pytest.mark.parametrize(("old", "new"), OLD_AND_NEW, ids=[o.split()[1] + ":" + o.split()[2] for o, _ in OLD_AND_NEW])
def test_an_old_spelling_means_what_it_meant_with_one_note(old, new, capsys):
    assert _parsed(old) == _parsed(new)
    notes = capsys.readouterr().err.strip().splitlines()
    assert notes and all(n.startswith("note: ") and "is deprecated, use" in n and "epipolar 0.3" in n for n in notes)
    assert len(notes) == len(set(notes)) <= 3  # one line per old word, never one per occurrence


def test_the_old_repeatable_options_still_take_their_values(capsys):
    cal = COMMANDS["calibrate-stereo"]
    ctx = cal.make_context("calibrate-stereo", ["--board", "chessboard:9x6:25mm", "-o", "r.json", "--left", "a/",
                                                "--left", "b/", "--right", "c/", "--split", "sbs"])
    assert ctx.params["old_left"] == ("a/", "b/") and ctx.params["old_right"] == ("c/",) and ctx.params["sbs"]
    arr = COMMANDS["calibrate-array"]
    ctx = arr.make_context("calibrate-array", ["--board", "chessboard:9x6:25mm", "-o", "a.json", "--camera", "c1=x/",
                                               "--camera", "c2=y/"])
    assert ctx.params["old_cameras"] == ("c1=x/", "c2=y/") and ctx.params["inputs"] == ()
    assert "--split sbs is deprecated" in capsys.readouterr().err


def test_old_spellings_refuse_what_they_never_took(capsys):
    assert main(["depth", "--rig", "r.json", "a.png", "--split", "tb", "-o", "o"]) == 2
    assert "--split takes only 'sbs'" in capsys.readouterr().err
    assert main(["run", "--rig", "r.json", "--left", "a*.png", "b.png", "--right", "c", "-o", "d.txt"]) == 2
    assert "the shell expanded a pattern; quote it" in capsys.readouterr().err
    assert main(["track", "--rig", "r.json", "l1.png", "l2.png", "l3.png", "-o", "t.csv"]) == 2
    assert "give LEFT RIGHT: two sources, got 3" in capsys.readouterr().err


#: ``git show 6b60c88:README.md``: every command of its sh blocks, one a line.
README_6B60C88 = [line for line in (Path(__file__).parent / "data" / "readme-6b60c88-commands.txt").read_text(
    encoding="utf-8").splitlines() if line.startswith("epipolar ")]


@pytest.mark.parametrize("line", README_6B60C88, ids=range(len(README_6B60C88)))
def test_the_readme_commands_of_6b60c88_still_parse(line):
    _parsed(line)


# --- old spellings, run ------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def world(tmp_path_factory):
    root = tmp_path_factory.mktemp("vocabulary")
    rig = demo_rig(image_size=ImageSize(320, 240))
    save_rig(root / "rig.json", rig)
    save_camera(root / "camera.json", rig.left)
    render_drive(rig, root / "drive", n_frames=2)
    left, right = (sorted((root / "drive" / side).iterdir()) for side in ("left", "right"))
    cv2.imwrite(str(root / "sbs.png"), np.hstack([cv2.imread(str(left[0])), cv2.imread(str(right[0]))]))
    return root, left, right


def test_old_spellings_run(world, capsys):
    root, left, right = world
    rig, sbs = str(root / "rig.json"), str(root / "sbs.png")
    runs = [
        ["depth", "--rig", rig, sbs, "--split", "sbs", "--out", str(root / "d"), "--range", "2m..40m", "-q"],
        ["rectify", "--rig", rig, str(left[0]), str(right[0]), "--out", str(root / "r"), "-q"],
        ["check", "--rig", rig, sbs, "--split", "sbs", "-q"],
        ["run", "--rig", rig, "--left", str(root / "drive" / "left"), "--right", str(root / "drive" / "right"),
         "--out", str(root / "d.txt"), "--every", "10ms", "--max-cycles", "2", "--no-health", "-q"],
        ["track", "--rig", rig, "--left", str(root / "drive" / "left"), "--right", str(root / "drive" / "right"),
         "--out", str(root / "t.csv"), "-q"],
        ["diff", str(root / "camera.json"), rig, "--camera", "left", "--plot", str(root / "diff.png"), "-q"],
        ["undistort", "--camera", str(root / "camera.json"), str(left[0]), "--out", str(root / "u"), "-q"],
    ]
    for argv in runs:
        code = main(argv)
        err = capsys.readouterr().err
        assert code in (0, 3, 4), (argv, err)  # check: 4 when the little scene has too few matches to tell
        assert "note: " in err and "is deprecated, use" in err, argv
    for made in ("d/depth.npy", "r/pair_lines.png", "d.txt", "t.csv", "diff.png", "u/camera_undistorted.json"):
        assert (root / made).is_file(), made
    assert "cycle: 2" in (root / "d.txt").read_text()


# --- tables are never cut -----------------------------------------------------------------------------------
def _wide_table() -> Table:
    t = Table(title="wide", show_edge=False)
    for i in range(12):
        t.add_column(f"column {i}")
    t.add_row(*[f"value-{i}-with-a-long-unbreakable-tail" for i in range(12)])
    return t


def test_tables_keep_their_full_width_in_a_file_or_a_pipe():
    out = io.StringIO()
    console.file = out
    try:
        assert not console.is_terminal and console.width == FILE_WIDTH
        console.print(_wide_table())
    finally:
        console.file = None  # type: ignore[assignment]
    text = out.getvalue()
    assert "…" not in text and all(f"value-{i}-with-a-long-unbreakable-tail" in text for i in range(12))
    assert "column 11" in text.splitlines()[1]  # one line of headers: nothing wrapped or cut


def test_tables_fold_in_a_narrow_terminal():
    out = io.StringIO()
    Console(file=out, force_terminal=True, width=60, color_system=None).print(_wide_table())
    text = out.getvalue()
    assert "…" not in text
    assert max(len(line) for line in text.splitlines()) <= 60
    letters = "".join(f"value-{i}-with-a-long-unbreakable-tail" for i in range(12))
    for ch in set(letters):  # every character of every value is there: folded onto more lines, not cut
        assert text.count(ch) >= letters.count(ch), ch
