"""``ripcli characterise``: demonstrations -> RIPs -> segments -> mixtures -> model file."""

from __future__ import annotations

import hashlib
import os
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import click
import numpy as np

from ripcli.api import fleet
from ripcli.characterise import fitting as pipeline
from ripcli.characterise import rip_search
from ripcli.cli.common import EXIT_CODES_HELP, EXIT_ERROR, EXIT_OK, EXIT_USAGE, State, fail, json_text, state
from ripcli.cli.many import gather_logs, logs_from_option, scheduler_option
from ripcli.cli.progress import counter, progress_callback
from ripcli.cli.render import model_summary_table, rip_report_table
from ripcli.cli.stdio import is_stdio, write_stdout
from ripcli.errors import RipcliError, RipcliWarning
from ripcli.io.manifest import read_manifest, resolve
from ripcli.io import mcap as mcap_io
from ripcli.io.files import check_output_path, make_output_directory, output_suffix
from ripcli.io.model_file import checked_model_text, dumps_model, model_from_text, save_model


@click.command(epilog=EXIT_CODES_HELP)
@click.argument("logs", nargs=-1, required=False, type=click.Path(dir_okay=False, path_type=Path))
@logs_from_option
@click.option("--manifest", metavar="BEHAVIOURS.json", default=None,
              type=click.Path(dir_okay=False, allow_dash=True, path_type=str),
              help='Fit one model per behaviour of {"name": ["log", ...]} into -o DIR/name.json.')
@click.option("-o", "--output", required=True, type=click.Path(path_type=Path),
              help="Model file to write (JSON, written atomically); - writes it to stdout; with --manifest, "
                   "its directory.")
@click.option("--seed", default=0, show_default=True, type=click.IntRange(min=0),
              help="Seed of every random choice (>= 0).")
@click.option("--name", default=None,
              help="Behaviour name stored in the model [default: output stem; 'behaviour' with -o -].")
@click.option("--rip-threshold", default=rip_search.DEFAULT_THRESHOLD_FRACTION, show_default=True,
              type=click.FloatRange(min=0.0, min_open=True, max=1.0),
              help="RIP spread tolerance as a fraction of the workspace diagonal.")
@click.option("--transit-quorum", default=0, show_default=True, type=click.IntRange(min=0), metavar="N",
              help="Drop RIPs the manipulator passes in transit (at or above its median speed) unless N or "
                   "more demonstrations support them: with 2-3, paths often meet by chance (4 drops those; "
                   "0 keeps every RIP, as the paper does, via points included).")
@click.option("--iterations", default=45, show_default=True, type=click.IntRange(min=1),
              help="Outer split/merge iterations per segment (paper: 45).")
@click.option("--em-iterations", default=500, show_default=True, type=click.IntRange(min=1),
              help="EM iterations per outer iteration (paper: 500).")
@click.option("--max-doubles", default=None, type=click.IntRange(min=1),
              help="Most doubles the model may hold (paper section 4): components go where they buy the "
                   "most likelihood; at least the RIPs plus one component per segment.  [default: no limit]")
@click.option("--selection", default="loo", show_default=True, type=click.Choice(["loo", "bic"]),
              help="How each segment's components and covariance structures are chosen: by leave-one-"
                   "demonstration-out likelihood (with >= 3 demonstrations) or by BIC alone.")
@click.option("--covariance", default="select", show_default=True, type=click.Choice(["select", "full"]),
              help="Covariances: full or block-diagonal per component, as the selection finds; full: the paper's.")
@click.option("--normalisation", default="select", show_default=True, type=click.Choice(["select", "full"]),
              help="A segment between two RIPs: rotated and scaled onto its chord (full, the paper's) or "
                   "shifted only, whichever predicts a left-out demonstration better (select; with "
                   "--selection loo, >= 3 demonstrations whose chords turn >= 10 degrees), or always full "
                   "(pieces whose ends are under 5 mm apart, which have no direction, are shifted either way).")
@click.option("--report", is_flag=True, help="Print the audit table of every candidate RIP.")
@click.option("--json", "as_json", is_flag=True, help="Print a machine-readable summary on stdout.")
@click.option("-j", "--jobs", default=1, show_default=True, type=click.IntRange(min=1),
              help="With --manifest: behaviours fitted in parallel worker processes.")
@scheduler_option
@click.pass_context
def characterise(ctx: click.Context, logs: tuple[Path, ...], logs_from: str | None, manifest: str | None,
                 output: Path, seed: int, name: str | None, rip_threshold: float, transit_quorum: int,
                 iterations: int,
                 em_iterations: int, max_doubles: int | None, selection: str, covariance: str,
                 normalisation: str, report: bool,
                 as_json: bool, jobs: int, scheduler: str | None) -> None:
    """Learn a behaviour model from two or more demonstration logs (paper section 2.1).

    With --manifest, one model per behaviour, locally (--jobs) or on a Dask cluster (--scheduler).
    """
    st = state()
    config = pipeline.CharacteriseConfig(rip_threshold=rip_threshold, transit_quorum=transit_quorum,
                                         iterations=iterations,
                                         em_iterations=em_iterations, max_doubles=max_doubles,
                                         selection=selection, covariance=covariance,
                                         normalisation=normalisation)
    if manifest is not None:
        if logs or logs_from is not None or name is not None or report:
            raise click.UsageError("--manifest names the behaviours and their logs: give no LOG, --logs-from, "
                                   "--name or --report with it")
        if is_stdio(output):  # '-' is stdout everywhere else: never a directory named '-'
            raise click.UsageError("-o -: a manifest writes one model per behaviour into a directory "
                                   "(-o DIR makes DIR/NAME.json); stdout cannot hold them")
        fitting = Fitting(config, seed, os.getcwd())
        ctx.exit(characterise_manifest(st, manifest, output, fitting, jobs, scheduler, as_json))
    logs = tuple(Path(log) for log in gather_logs(logs, logs_from, allow_dash=False))
    to_stdout = is_stdio(output)
    if to_stdout and as_json:
        fail("-o - writes the model to stdout; --json would mix a summary into it (choose one)", EXIT_USAGE)
    if not to_stdout:
        check_output_path(output, logs)
        output_suffix(output, (".json",), "model")  # a mistyped `-o demo.mcap` must not replace a log
    with progress_callback(st) as callback:
        result = fit_model(logs, name=name or ("behaviour" if to_stdout else output.stem), seed=seed,
                           config=config, warn=st.warn, callback=callback)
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


def fit_model(logs: Sequence[Path], *, name: str, seed: int, config: pipeline.CharacteriseConfig,
              warn: Callable[[str], None], callback: Any = None) -> pipeline.Characterisation:
    """Read the logs and characterise them: one model, the same whether alone or from a manifest."""
    demos = [mcap_io.read_demonstration(path) for path in logs]
    for path, demo in zip(logs, demos, strict=True):
        if demo.metadata.get("salvaged"):
            warn(f"{path}: salvaged from a truncated recording ({demo.n_samples} samples, "
                 f"{demo.duration:.3f} s); it may end before the behaviour does")
    provenance = {"logs": [{"file": path.name, "sha256": _sha256(path)} for path in logs], "seed": seed}
    return pipeline.characterise(demos, config, rng=np.random.default_rng(seed), name=name,
                                 names=[str(p) for p in logs], provenance=provenance, callback=callback)


# ------------------------------------------------------------------------- --manifest: many behaviours

@dataclass(frozen=True)
class Fitting:
    """What every behaviour's fit shares (sent once per worker)."""

    config: pipeline.CharacteriseConfig
    seed: int
    cwd: str  # the client's: relative log paths are read from here, wherever the worker runs


def fit_task(item: tuple[str, tuple[str, ...], str], fitting: Fitting) -> dict[str, Any]:
    """One behaviour of a manifest: its model and summary, or its error (a local or Dask worker)."""
    name, logs, output = item
    messages: list[str] = []
    outcome: dict[str, Any] = {"behaviour": name, "model": output, "summary": None, "error": None}
    with warnings.catch_warnings(record=True) as caught:  # shown by the client
        warnings.simplefilter("always", RipcliWarning)
        try:
            result = fit_model([Path(resolve(log, fitting.cwd)) for log in logs], name=name,
                               seed=fitting.seed, config=fitting.config, warn=messages.append)
            # the model travels as its file's text: a model holds read-only views that do not pickle
            outcome["summary"], outcome["text"] = summary_json(result, Path(output)), dumps_model(result.model)
        except RipcliError as exc:
            outcome["error"] = f"{name}: {exc}"
    found = messages + [str(w.message) for w in caught if issubclass(w.category, RipcliWarning)]
    outcome["warnings"] = [f"{name}: {message}" for message in found]  # which behaviour, with --jobs interleaving
    return outcome


def characterise_manifest(st: State, manifest: str, out_dir: Path, fitting: Fitting, jobs: int,
                          scheduler: str | None, as_json: bool) -> int:
    """Fit every behaviour of the manifest; each model file is written as soon as its fit is done."""
    behaviours = read_manifest(manifest)
    if out_dir.exists() and not out_dir.is_dir():
        raise click.UsageError(f"-o {out_dir}: with --manifest, -o is the directory of the models")
    make_output_directory(out_dir)  # before any fit: not one "cannot write" per behaviour after all of them
    items = []
    for name, logs in behaviours:
        target = out_dir / f"{name}.json"
        check_output_path(target, logs, writable=False)  # the directory was probed once, above
        items.append((name, tuple(logs), str(target)))

    def finished(index: int, outcome: dict[str, Any]) -> None:
        advance()
        for message in outcome["warnings"]:
            st.warn(message)
        if outcome["error"] is not None:
            st.error(outcome['error'])
            return
        try:
            save_model(outcome["model"], model_from_text(outcome.pop("text"), source=outcome["model"]))
        except RipcliError as exc:
            outcome["summary"], outcome["error"] = None, f"{outcome['behaviour']}: {exc}"
            st.error(outcome['error'])
            return
        st.info(f"wrote {outcome['model']} ({outcome['summary']['n_doubles']} doubles)")

    def failed(item: tuple[str, tuple[str, ...], str], exc: BaseException) -> dict[str, Any]:
        reason = "every Dask worker that fitted it died" if fleet.is_killed_worker(exc) else \
            f"internal error ({type(exc).__name__}: {exc}) - this is a bug in ripcli; please report it"
        return {"behaviour": item[0], "model": item[2], "summary": None, "error": f"{item[0]}: {reason}",
                "warnings": []}

    with counter(st, "characterise", len(items)) as advance, \
            fleet.open_pool(min(jobs, len(items)), scheduler) as pool:
        outcomes = list(pool.map(fit_task, items, fitting, on_done=finished, on_error=failed))
    code = EXIT_ERROR if any(outcome["error"] for outcome in outcomes) else EXIT_OK
    if as_json:
        rows = [{key: outcome[key] for key in ("behaviour", "model", "error", "summary")} for outcome in outcomes]
        st.stdout.print_json(json_text({"models": rows, "exit_code": code}))
    return code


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
                  "K": rip.K, "spread": rip.spread, "normalised_time": rip.normalised_time, "frame": rip.frame}
                 for i, rip in enumerate(model.rips)],
        "candidates": [{"fiducials": list(v.rip.fiducials), "kind": v.rip.kind, "frame": v.rip.frame,
                        "kept": v.kept,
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
