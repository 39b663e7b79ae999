"""gcs.cli: ``--help`` and bad flags answer without importing the heavy libraries.

Not a timing test (the machine is shared): what is imported is behaviour, and it is what made
``sweepsearch --help`` take seconds. benchmarks/bench_cli.py measures the time.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from gcs import cli
from gcs.commands import plan as plan_command
from gcs.commands import simulate as simulate_command

ROOT = Path(__file__).resolve().parents[3]
HEAVY = ("matplotlib", "scipy", "shapely", "pyproj", "numpy", "rich", "pymavlink", "mavsdk")


def _imported_after(code: str) -> dict[str, object]:
    """Run ``code`` in a fresh interpreter; which HEAVY modules it imported, and its result."""
    body = "".join(f"        {line}\n" for line in code.splitlines())
    script = (
        "import contextlib, io, json, sys\n"
        "out = {'rc': None}\n"
        "with contextlib.redirect_stdout(io.StringIO()), "
        "contextlib.redirect_stderr(io.StringIO()):\n"
        "    try:\n"
        f"{body}"
        "    except SystemExit as exc:\n"
        "        out['rc'] = exc.code\n"
        f"out['heavy'] = sorted(m for m in {HEAVY!r} if m in sys.modules)\n"
        "print(json.dumps(out))\n"
    )
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          cwd=ROOT, timeout=120, check=False)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_importing_the_cli_imports_no_heavy_library() -> None:
    got = _imported_after("import gcs.cli")
    assert got["heavy"] == []


@pytest.mark.parametrize("argv", [["--help"], *[[name, "--help"] for name in cli.SUBCOMMANDS],
                                  ["plan", "--bogus"], ["run", "--out", "x"],
                                  ["bogus-command"]],
                         ids=lambda a: " ".join(a))
def test_help_and_argument_errors_import_no_heavy_library(argv: list[str]) -> None:
    got = _imported_after(f"from gcs.cli import main\nmain({argv!r})")
    # campaign's parser lists sitl_mock.campaign's algorithms and bands, which need numpy
    allowed = {"numpy", "shapely", "pyproj"} if argv[0] == "campaign" else set()
    assert set(got["heavy"]) <= allowed  # type: ignore[arg-type]
    assert got["rc"] == (0 if "--help" in argv else 2)


def test_a_bad_flag_value_is_refused_before_the_heavy_imports(tmp_path: Path) -> None:
    out = tmp_path / "out"
    got = _imported_after(f"from gcs.cli import main\n"
                          f"out['rc'] = main(['plan', '--drones', '0', '--out', {str(out)!r}])")
    assert got == {"rc": 2, "heavy": []}


def test_the_summaries_are_the_modules_own() -> None:
    parser = cli.build_parser()  # every sub-parser in full, as before
    sub = next(a for a in parser._actions if a.dest == "command")
    helps = {a.dest: a.help for a in sub._choices_actions}
    assert helps == cli.SUBCOMMANDS


def test_the_parsers_spelled_out_choices_match_their_sources() -> None:
    from gcs.exports.qgc_plan import FIRMWARE_TYPES
    from mission.strategies import ALGORITHMS

    assert set(plan_command.AUTOPILOTS) == set(FIRMWARE_TYPES)
    assert simulate_command.ALGORITHMS == ALGORITHMS


def test_top_level_help_lists_every_subcommand(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        cli.main(["--help"])
    assert exc.value.code == 0
    text = capsys.readouterr().out
    for name in cli.SUBCOMMANDS:
        assert name in text
    assert "split an area among drones" in text


def test_only_the_chosen_subcommand_is_built_in_full() -> None:
    parser = cli.build_parser(["plan"])
    args = parser.parse_args(["plan", "--out", "x", "--drones", "2"])
    assert args.run is plan_command.run and args.drones == "2"
    assert cli._chosen(["-v", "simulate", "--seed", "3"]) == ["simulate"]
    assert cli._chosen(["--help"]) == [] and cli._chosen(["nope"]) == []


def test_the_exit_code_says_the_flight_first_then_whether_its_outputs_are_whole() -> None:
    from gcs.commands.run import EXIT_OUTPUTS_INCOMPLETE, exit_code, summary_line

    whole = {"complete": True}
    gap = {"complete": False, "unwritten": ["run_state.json"],
           "dropped_records": {"flight.tlog": 40}, "lost": {}, "error": "ENOSPC (No space)"}
    assert exit_code({"outcome": "deployed", "outputs": whole}) == 0
    assert exit_code({"outcome": "landed", "outputs": gap}) == EXIT_OUTPUTS_INCOMPLETE
    assert exit_code({"outcome": "time limit", "outputs": gap}) == 1
    assert exit_code({"outcome": "no drone left", "outputs": whole}) == 1
    result = {"outcome": "deployed", "outputs": gap, "detected": [], "served": 5,
              "ended_s": 100.0}
    assert summary_line(result, Path("out")).splitlines()[-1] == (
        "outputs incomplete (ENOSPC (No space)): not written: flight.tlog, run_state.json")
