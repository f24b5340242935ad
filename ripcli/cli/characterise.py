"""``ripcli characterise``: demonstrations -> RIPs -> segments -> mixtures -> model file."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import click

from ripcli.api.characterise import Fitting, characterise_logs, characterise_manifest, summary_json
from ripcli.api.update import update_json, update_logs
from ripcli.characterise import CharacteriseConfig
from ripcli.characterise.rip_search import DEFAULT_THRESHOLD_FRACTION
from ripcli.cli.common import (
    EXIT_CODES_HELP,
    EXIT_ERROR,
    EXIT_OK,
    EXIT_USAGE,
    FiniteFloatRange,
    State,
    fail,
    json_text,
    state,
)
from ripcli.cli.many import gather_logs, logs_from_option, scheduler_option
from ripcli.cli.progress import counter, progress_callback
from ripcli.cli.render import model_summary_table, rip_report_table
from ripcli.cli.stdio import is_stdio, not_stdio, write_stdout
from ripcli.io.manifest import read_manifest
from ripcli.io.model_file import checked_model_text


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
@click.option("--rip-threshold", default=DEFAULT_THRESHOLD_FRACTION, show_default=True,
              type=FiniteFloatRange(min=0.0, min_open=True, max=1.0),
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
@click.option("--selection", default="loo", show_default=True,
              type=click.Choice(["loo", "loo-1se", "loo-lean", "loo-flat", "bic"]),
              help="How each segment's components and covariance structures are chosen: by leave-one-"
                   "demonstration-out likelihood (with >= 3 demonstrations; loo-1se: the smallest size within "
                   "one standard error of the best; loo-lean / loo-flat: every double must buy 0.25 / 2 nats "
                   "of held-out likelihood per demonstration, so the size grows less with the number of "
                   "demonstrations) or by BIC alone.")
@click.option("--covariance", default="select", show_default=True, type=click.Choice(["select", "full"]),
              help="Covariances: full or block-diagonal per component, as the selection finds; full: the paper's.")
@click.option("--normalisation", default="select", show_default=True, type=click.Choice(["select", "full"]),
              help="A segment between two RIPs: rotated and scaled onto its chord (full, the paper's) or "
                   "shifted only, whichever predicts a left-out demonstration better (select; with "
                   "--selection loo, >= 3 demonstrations whose chords turn >= 10 degrees), or always full "
                   "(pieces whose ends are under 5 mm apart, which have no direction, are shifted either way).")
@click.option("--align", default="none", show_default=True, type=click.Choice(["none", "dtw"]),
              help="Register each segment's pieces in time before the fit: dtw aligns them to their DTW "
                   "barycentre, fits over aligned time and stores their typical timing (model format 1.5); "
                   "a loop whose timing varies keeps its size. none: the paper's p(x, T) over real time.")
@click.option("--em", "em", default="default", show_default=True, type=click.Choice(["default", "literal"]),
              help="The split/merge EM: ripcli's (floor, selection and covariance as above), or literal: "
                   "paper section 2.1.4 as written (all --iterations, the last mixture kept, an eigenvalue "
                   "floor, components with pi < K/S destroyed; full covariances), the paper's baseline.")
@click.option("--routes/--no-routes", default=True, show_default=True,
              help="Where a segment's demonstrations went round something on different sides (routes), fit "
                   "each route's demonstrations apart so the model keeps every route; --no-routes: the "
                   "paper's one mixture over all of them.")
@click.option("--updatable", is_flag=True,
              help="Store the sufficient statistics --update needs (model format 1.7; their doubles are shown).")
@click.option("--update", "update_from", metavar="MODEL.json", default=None,
              type=click.Path(dir_okay=False, path_type=Path),
              help="Update this model (made with --updatable) with the LOGs as new demonstrations, without the "
                   "old logs; -o is the updated model.")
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
                 normalisation: str, align: str, em: str, routes: bool, updatable: bool, update_from: Path | None,
                 report: bool, as_json: bool, jobs: int, scheduler: str | None) -> None:
    """Learn a behaviour model from two or more demonstration logs (paper section 2.1).

    With --manifest, one model per behaviour, locally (--jobs) or on a Dask cluster (--scheduler).
    """
    st = state()
    config = CharacteriseConfig(rip_threshold=rip_threshold, transit_quorum=transit_quorum, iterations=iterations,
                                em_iterations=em_iterations, max_doubles=max_doubles, selection=selection,
                                covariance=covariance, normalisation=normalisation, align=align, em=em,
                                routes=routes)
    if manifest is not None:
        if logs or logs_from is not None or name is not None or report:
            raise click.UsageError("--manifest names the behaviours and their logs: give no LOG, --logs-from, "
                                   "--name or --report with it")
        if is_stdio(output):  # '-' is stdout everywhere else: never a directory named '-'
            raise click.UsageError("-o -: a manifest writes one model per behaviour into a directory "
                                   "(-o DIR makes DIR/NAME.json); stdout cannot hold them")
        ctx.exit(characterise_many(st, manifest, output, Fitting(config, seed, os.getcwd()), jobs, scheduler,
                                   as_json))
    logs = tuple(Path(log) for log in gather_logs(logs, logs_from, allow_dash=False))
    to_stdout = is_stdio(output)
    if to_stdout and as_json:
        fail("-o - writes the model to stdout; --json would mix a summary into it (choose one)", EXIT_USAGE)
    if update_from is not None:
        ctx.exit(characterise_update(st, update_from, list(logs), output, seed, config, name, as_json))
    with progress_callback(st) as callback:
        result = characterise_logs(logs, name=name or ("behaviour" if to_stdout else output.stem), seed=seed,
                                   config=config, output=None if to_stdout else output, warn=st.warn,
                                   callback=callback, sources=not_stdio([logs_from] if logs_from else []),
                                   updatable=updatable)
    if to_stdout:
        write_stdout(checked_model_text(result.model))
    if as_json:
        st.stdout.print_json(json_text(summary_json(result, output)))
        return
    if report:
        st.stdout.print(rip_report_table(result.verdicts, result.kept, result.orientations))
    if not st.quiet:
        st.stderr.print(model_summary_table(result.model))
        extra = "" if result.model.statistics is None else \
            f" + {result.model.statistics.n_doubles} doubles of update statistics"
        st.info(f"wrote {'the model to stdout' if to_stdout else output} ({result.model.n_doubles} doubles{extra})")


def characterise_update(st: State, model: Path, logs: list[Path], output: Path, seed: int,
                        config: CharacteriseConfig, name: str | None, as_json: bool) -> int:
    """--update: the model updated with the logs (ripcli.api.update), a line per segment, the notes."""
    to_stdout = is_stdio(output)
    result = update_logs(model, logs, output=None if to_stdout else output, seed=seed, config=config, name=name)
    if to_stdout:
        write_stdout(checked_model_text(result.model))
    if as_json:
        st.stdout.print_json(json_text(update_json(result, None if to_stdout else output)))
        return EXIT_OK
    if not st.quiet:
        for segment in result.segments:
            st.info(f"segment {segment.index}: {segment.how} ({segment.components[0]} -> {segment.components[1]} "
                    f"components; new pieces {segment.new_log_likelihood:.2f} nats/row, least training piece "
                    f"{segment.training_least:.2f})")
        for note in result.notes:
            st.info(note)
        st.info(f"wrote {'the model to stdout' if to_stdout else output} ({len(logs)} new demonstrations, "
                f"{result.model.statistics.n_demonstrations} in all)")
    return EXIT_OK


def characterise_many(st: State, manifest: str, out_dir: Path, fitting: Fitting, jobs: int,
                      scheduler: str | None, as_json: bool) -> int:
    """--manifest: every behaviour's fit (ripcli.api.characterise), one line each as it finishes."""
    behaviours = read_manifest(manifest)
    if out_dir.exists() and not out_dir.is_dir():
        raise click.UsageError(f"-o {out_dir}: with --manifest, -o is the directory of the models")
    with counter(st, "characterise", len(behaviours)) as advance:
        def finished(outcome: dict[str, Any]) -> None:
            advance()
            for message in outcome["warnings"]:
                st.warn(message)
            if outcome["error"] is not None:
                st.error(outcome["error"])
            else:
                st.info(f"wrote {outcome['model']} ({outcome['summary']['n_doubles']} doubles)")

        outcomes = characterise_manifest(behaviours, out_dir, fitting, jobs=jobs, scheduler=scheduler,
                                         on_done=finished, sources=not_stdio([manifest]))
    code = EXIT_ERROR if any(outcome["error"] for outcome in outcomes) else EXIT_OK
    if as_json:
        rows = [{key: outcome[key] for key in ("behaviour", "model", "error", "summary")} for outcome in outcomes]
        st.stdout.print_json(json_text({"models": rows, "exit_code": code}))
    return code
