"""``ripcli record``: demonstrations into canonical MCAP logs (replay a trace, or synthesise a set)."""

from __future__ import annotations

import contextlib
from collections.abc import Sequence
from pathlib import Path

import click
from rich.table import Table

from ripcli.api import record as recording
from ripcli.cli.common import EXIT_CODES_HELP, FiniteFloatRange, json_text, state
from ripcli.cli.stdio import is_stdio, not_stdio, one_stdin, read_stdin
from ripcli.core.demonstration import Demonstration
from ripcli.errors import OutputError
from ripcli.io import mcap as mcap_io
from ripcli.io.files import check_output_path, output_suffix


@click.group(epilog=EXIT_CODES_HELP)
def record() -> None:
    """Make canonical demonstration logs (docs/log-format.md): replay a trace, or synthesise."""


def _summary(rows: Sequence[tuple[Path, Demonstration]]) -> Table:
    """One row per written log; file names only (the directory is in the title) so it fits a terminal."""
    folder = rows[0][0].parent if rows else Path(".")
    table = Table(title=f"Recorded demonstrations in {folder}", title_justify="left")
    for column, justify in [("file", "left"), ("samples", "right"), ("duration s", "right"),
                            ("fiducials", "left")]:
        table.add_column(column, justify=justify)
    for path, demo in rows:
        table.add_row(path.name, str(demo.n_samples), f"{demo.duration:.3f}", ", ".join(demo.fiducials))
    return table


def logs_json(rows: Sequence[tuple[Path, Demonstration]]) -> dict:
    """``--json`` of both record commands: one entry per written log (docs/cli.md)."""
    return {"logs": [{"path": str(path), "samples": demo.n_samples, "duration_s": demo.duration,
                      "start_ns": demo.start_ns, "n_dims": demo.n_dims, "fiducials": sorted(demo.fiducials),
                      "source": demo.metadata.get("source")} for path, demo in rows]}


def _report(rows: Sequence[tuple[Path, Demonstration]], as_json: bool) -> None:
    st = state()
    if as_json:
        st.stdout.print_json(json_text(logs_json(rows)))
    elif not st.quiet:
        st.stderr.print(_summary(rows))


@record.command(epilog=EXIT_CODES_HELP)
@click.argument("trace", type=click.Path(path_type=Path))
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False, path_type=Path),
              help="Canonical log to write (.mcap, written atomically).")
@click.option("--fiducials", "fiducials_path", type=click.Path(dir_okay=False, path_type=Path),
              help="Fiducial file (JSON, metres) [default: <TRACE stem>.fiducials.json if it exists].")
@click.option("--topic", help="Pose topic of a log or bag [default: the only pose-typed topic; /tf with "
                             "--tool-frame].")
@click.option("--tool-frame", metavar="FRAME",
              help="Read the pose from the /tf transforms of this child frame (a tool tracked on /tf).")
@click.option("--units", type=click.Choice(["m", "mm"]),
              help="Units of the trace [default: m; mm for /Geomagic/pose].")
@click.option("--rate", type=FiniteFloatRange(min=0.0, min_open=True),
              help="Resample onto a uniform grid at this rate, Hz (linear interpolation) "
                   "[default: as recorded].")
@click.option("--json", "as_json", is_flag=True, help="Print what was written as JSON on stdout.")
@click.option("--follow", "follow", is_flag=True,
              help="TRACE is an MCAP log still being written: read it as it grows, to its footer, --duration or "
                   "--idle (a ws://HOST:PORT TRACE is always followed).")
@click.option("--duration", type=FiniteFloatRange(min=0.0, min_open=True), default=None, metavar="SECONDS",
              help="With ws://HOST:PORT (a Foxglove WebSocket server) or --follow: record this many seconds "
                   "of log time.")
@click.option("--idle", type=FiniteFloatRange(min=0.0, min_open=True), default=10.0, show_default=True,
              metavar="SECONDS", help="With ws:// or --follow: stop after this long without new data.")
def replay(trace: Path, output: Path, fiducials_path: Path | None, topic: str | None, tool_frame: str | None,
           units: str | None, rate: float | None, as_json: bool, follow: bool, duration: float | None,
           idle: float) -> None:
    """Turn a CSV trace (- for stdin), a ROS 2 bag or a Foxglove-style MCAP into one canonical log.

    \b
    CSV: header t,x,y[,z] (any csv dialect: quoted cells, comma, semicolon or tab); t in
    seconds on any clock (a negative start moves the origin, with a warning); positions in --units.
    ROS 2 bag: a bag directory, a .mcap or .db3 file, compressed or not (needs
    pip install 'ripcli[ros2]'); PoseStamped, PoseWithCovarianceStamped, PointStamped,
    TransformStamped or Odometry on --topic, or the /tf frame of --tool-frame; fiducials from
    /tf and /tf_static children of the pose frame. Times are header stamps when all are
    non-zero, else log times. A fiducial named `start` is added at the first sample if missing.
    """
    if follow or str(trace).startswith(("ws:/", "wss:/")):  # click's Path keeps ws:// as ws:/
        from ripcli.api.live import record_live
        from ripcli.cli.common import state

        source = str(trace)
        if source.startswith(("ws:/", "wss:/")) and "://" not in source:  # Path("ws://h:p") is "ws:/h:p"
            source = source.replace(":/", "://", 1)
        if tool_frame is not None or units is not None or rate is not None:
            raise click.UsageError("--tool-frame, --units and --rate do not apply to a live source")
        check_output_path(output, [] if "://" in source else [trace])
        output_suffix(output, (".mcap",), "log")
        st = state()
        demo = record_live(source, duration=duration, idle=idle, topic=topic,
                           fiducials_path=None if fiducials_path is None else str(fiducials_path),
                           note=lambda message: st.stderr.print(f"ripcli: note: {message}"))
        mcap_io.write_demonstration(output, demo)
        _report([(output, demo)], as_json)
        return
    if duration is not None:
        raise click.UsageError("--duration applies to a ws:// source or --follow")
    one_stdin(trace, fiducials_path)
    text = read_stdin("a CSV trace") if is_stdio(trace) else None
    fiducials_text = read_stdin("a fiducial file") if is_stdio(fiducials_path) else None
    sources = [trace] + [p for p in [recording.fiducial_source(trace, fiducials_path)] if p is not None]
    check_output_path(output, not_stdio(sources))
    output_suffix(output, (".mcap",), "log")  # a mistyped `-o model.json` must not replace a model
    demo = recording.replay(trace, fiducials_path=fiducials_path, topic=topic, units=units, rate=rate,
                            tool_frame=tool_frame, text=text, fiducials_text=fiducials_text)
    mcap_io.write_demonstration(output, demo)
    _report([(output, demo)], as_json)


@record.command(epilog=EXIT_CODES_HELP)
@click.option("--scenario", default="line-drawing", show_default=True, help="Scenario to synthesise.")
@click.option("--variant", default="correct", show_default=True,
              help="Variant of the scenario (line-drawing: correct, skip-dip, line-elsewhere, reversed; "
                   "detour-2/3/4, turned-3, reach-2/3: balanced, unbalanced, unbalanced-last, dominant, through"
                   "[, skip-press]; pour: correct, no-tilt, wrong-way, wobble; brush: correct, wrong-angle).")
@click.option("--demos", "n_demos", required=True, type=click.IntRange(min=1),
              help="How many demonstrations.")
@click.option("--seed", required=True, type=click.IntRange(min=0), help="Seed; demo i uses child i of it.")
@click.option("--rate", type=FiniteFloatRange(min=0.0, min_open=True),
              help="Log rate, Hz [default: the scenario's, 1000].")
@click.option("-o", "--output", "out_dir", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="Directory for demo-000.mcap, demo-001.mcap, ... (created if missing).")
@click.option("--turn-objects", is_flag=True,
              help="line-drawing: turn the paper on the table (yaw uniform over +-180 deg, the line fixed on "
                   "the sheet); the paper fiducial carries its orientation.")
@click.option("--json", "as_json", is_flag=True, help="Print what was written as JSON on stdout.")
def synth(scenario: str, variant: str, n_demos: int, seed: int, rate: float | None, out_dir: Path,
          turn_objects: bool, as_json: bool) -> None:
    """Synthesise demonstrations with the simulated stylus; same seed, same bytes."""
    from ripcli.simulate.scenarios import SCENARIOS  # deferred: loads the simulation stack

    if scenario not in SCENARIOS:
        raise click.BadParameter(f"{scenario!r}; known: {', '.join(SCENARIOS)}", param_hint="--scenario")
    if variant not in SCENARIOS[scenario]:
        raise click.BadParameter(f"{variant!r}; {scenario} has {', '.join(SCENARIOS[scenario])}",
                                 param_hint="--variant")
    made = [parent for parent in (out_dir, *out_dir.parents) if not parent.exists()]
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{out_dir}: cannot create the output directory ({exc.strerror})") from exc
    rows = []
    demos = recording.synthesise_set(scenario, n=n_demos, seed=seed, variant=variant, rate=rate,
                                     turn_objects=turn_objects)
    try:
        for index, demo in enumerate(demos):
            path = out_dir / recording.demo_file_name(index)
            mcap_io.write_demonstration(path, demo)
            rows.append((path, demo))
    except BaseException:
        if not rows:  # nothing written: the directories this run made go too (a failed run leaves nothing)
            for parent in made:
                with contextlib.suppress(OSError):
                    parent.rmdir()
        raise
    _report(rows, as_json)
