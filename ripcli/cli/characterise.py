"""``ripcli characterise``: demonstrations -> RIPs -> segments -> mixtures -> model file."""

from __future__ import annotations

import hashlib
from pathlib import Path

import click
import numpy as np

from ripcli import mcap_io, pipeline, rips
from ripcli.cli.common import EXIT_CODES_HELP, EXIT_USAGE, fail, json_text, state
from ripcli.cli.progress import progress_callback
from ripcli.cli.render import model_summary_table, rip_report_table
from ripcli.cli.stdio import is_stdio, write_stdout
from ripcli.fsio import check_output_path, output_suffix
from ripcli.model_file import checked_model_text, save_model


@click.command(epilog=EXIT_CODES_HELP)
@click.argument("logs", nargs=-1, required=True, type=click.Path(dir_okay=False, path_type=Path))
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False, path_type=Path),
              help="Model file to write (JSON, written atomically); - writes it to stdout.")
@click.option("--seed", default=0, show_default=True, type=click.IntRange(min=0),
              help="Seed of every random choice (>= 0).")
@click.option("--name", default=None,
              help="Behaviour name stored in the model [default: output stem; 'behaviour' with -o -].")
@click.option("--rip-threshold", default=rips.DEFAULT_THRESHOLD_FRACTION, show_default=True,
              type=click.FloatRange(min=0.0, min_open=True, max=1.0),
              help="RIP spread tolerance as a fraction of the workspace diagonal.")
@click.option("--iterations", default=45, show_default=True, type=click.IntRange(min=1),
              help="Outer split/merge iterations per segment (paper: 45).")
@click.option("--em-iterations", default=500, show_default=True, type=click.IntRange(min=1),
              help="EM iterations per outer iteration (paper: 500).")
@click.option("--max-doubles", default=None, type=click.IntRange(min=1),
              help="Most doubles the model may hold (paper section 4): components go where they buy the "
                   "most likelihood; at least the RIPs plus one component per segment.  [default: no limit]")
@click.option("--report", is_flag=True, help="Print the audit table of every candidate RIP.")
@click.option("--json", "as_json", is_flag=True, help="Print a machine-readable summary on stdout.")
def characterise(logs: tuple[Path, ...], output: Path, seed: int, name: str | None, rip_threshold: float,
                 iterations: int, em_iterations: int, max_doubles: int | None, report: bool,
                 as_json: bool) -> None:
    """Learn a behaviour model from two or more demonstration logs (paper section 2.1)."""
    st = state()
    to_stdout = is_stdio(output)
    if to_stdout and as_json:
        fail("-o - writes the model to stdout; --json would mix a summary into it (choose one)", EXIT_USAGE)
    if not to_stdout:
        check_output_path(output, logs)
        output_suffix(output, (".json",), "model")  # a mistyped `-o demo.mcap` must not replace a log
    demos = [mcap_io.read_demonstration(path) for path in logs]
    for path, demo in zip(logs, demos, strict=True):
        if demo.metadata.get("salvaged"):
            st.warn(f"{path}: salvaged from a truncated recording ({demo.n_samples} samples, "
                    f"{demo.duration:.3f} s); it may end before the behaviour does")
    config = pipeline.CharacteriseConfig(rip_threshold=rip_threshold, iterations=iterations,
                                         em_iterations=em_iterations, max_doubles=max_doubles)
    provenance = {"logs": [{"file": path.name, "sha256": _sha256(path)} for path in logs], "seed": seed}
    with progress_callback(st) as callback:
        result = pipeline.characterise(demos, config, rng=np.random.default_rng(seed),
                                       name=name or ("behaviour" if to_stdout else output.stem),
                                       names=[str(p) for p in logs],
                                       provenance=provenance, callback=callback)
    if to_stdout:
        write_stdout(checked_model_text(result.model))
    else:
        save_model(output, result.model)
    if as_json:
        st.stdout.print_json(json_text(summary_json(result, output)))
        return
    if report:
        st.stdout.print(rip_report_table(result.verdicts, result.kept))
    if not st.quiet:
        st.stderr.print(model_summary_table(result.model))
        st.info(f"wrote {'the model to stdout' if to_stdout else output} ({result.model.n_doubles} doubles)")


def summary_json(result: pipeline.Characterisation, output: Path) -> dict:
    model = result.model
    kept_index = {id(rip): i for i, rip in enumerate(result.kept)}
    return {
        "model": str(output),
        "name": model.name,
        "n_dims": model.n_dims,
        "n_doubles": model.n_doubles,
        "threshold_spread_m": float(np.sqrt(result.threshold)),
        "rips": [{"index": i, "kind": rip.kind, "fiducials": list(rip.fiducials), "offset": list(rip.offset),
                  "K": rip.K, "spread": rip.spread, "normalised_time": rip.normalised_time}
                 for i, rip in enumerate(model.rips)],
        "candidates": [{"fiducials": list(v.rip.fiducials), "kind": v.rip.kind, "kept": v.kept,
                        "rip": kept_index.get(id(v.rip)), "reason": v.reason,
                        "spread": float(v.rip.spread),
                        "normalised_time": float(np.mean(v.rip.normalised_times))} for v in result.verdicts],
        "segments": [{"index": i, "start_rip": s.start_rip, "end_rip": s.end_rip, "normalisation": s.kind,
                      "duration_mean": s.duration_mean, "n_components": s.mixture.n_components,
                      "converged": fit.converged}
                     for i, (s, fit) in enumerate(zip(model.segments, result.fits, strict=True))],
    }


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()
