"""``ripcli inspect``: what a model file holds, and whether it is intact."""

from __future__ import annotations

from pathlib import Path

import click

from ripcli.cli.common import EXIT_CODES_HELP, json_text, state
from ripcli.cli.render import model_summary_table, rips_table
from ripcli.cli.stdio import is_stdio, read_stdin
from ripcli.gmm import mixture_blocks
from ripcli.io.model_file import MAX_FILE_BYTES, load_model, model_from_text, model_to_dict
from ripcli.model import BehaviourModel, ModelRip
from ripcli.recognise.matching import rip_tolerances


@click.command(epilog=EXIT_CODES_HELP)
@click.argument("model_path", metavar="MODEL.json", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON on stdout.")
@click.option("--verify", is_flag=True,
              help="Only check the file (schema, numbers, digest); print 'ok' and exit 0, or the problem and 1.")
def inspect(model_path: Path, as_json: bool, verify: bool) -> None:
    """Show a model's RIPs, segments, components and size in doubles (paper section 4); - reads stdin."""
    st = state()
    if is_stdio(model_path):
        model = model_from_text(read_stdin("a model file", MAX_FILE_BYTES), source="-", require_digest=verify)
    else:
        model = load_model(model_path, require_digest=verify)  # validates everything, checks the digest
    if verify:
        st.stdout.print(f"{model_path}: ok ({model_to_dict(model)['digest']})")
        return
    if as_json:
        st.stdout.print_json(json_text(inspect_json(model)))
        return
    st.stdout.print(rips_table(model))
    st.stdout.print(model_summary_table(model))
    if model.calibration is not None:
        loo = model.calibration.loo_scores
        st.stdout.print(f"calibration: {len(loo)} training demonstrations, leave-one-out per-sample "
                        f"log-likelihood {loo.min():.2f} .. {loo.max():.2f}")


def rip_orientation_json(rip: ModelRip) -> dict:
    """A RIP's tool orientation for ``inspect --json`` (model format 1.6): its spread in degrees, and where
    the demonstrations agree, the mean quaternion and its frame; {} for a position-only RIP."""
    if rip.orientation_spread is None:
        return {}
    return {"orientation_spread_degrees": rip.orientation_spread,
            "orientation": None if rip.orientation is None else [float(v) for v in rip.orientation],
            "orientation_frame": rip.orientation_frame,
            **({"found_by": "orientation"} if rip.by_orientation else {})}  # 1.8: precise in orientation only


def inspect_json(model: BehaviourModel) -> dict:
    return {
        "name": model.name,
        "n_dims": model.n_dims,
        "units": model.units,
        "fiducials": list(model.fiducials),
        "required_fiducials": list(model.required_fiducials),
        "oriented_fiducials": list(model.oriented_fiducials),
        "n_doubles": model.n_doubles,
        "rip_doubles": model.rip_doubles,
        "segment_doubles": list(model.segment_doubles),
        "n_rips": len(model.rips),
        "n_segments": len(model.segments),
        "n_components": [s.mixture.n_components for s in model.segments],
        "covariance_blocks": [[[list(b) for b in blocks] for blocks in mixture_blocks(s.mixture)]
                              for s in model.segments],
        "rips": [{"kind": r.kind, "fiducials": list(r.fiducials), "offset": [float(v) for v in r.offset],
                  "K": r.K, "spread": r.spread, "tolerance": tolerance, "normalised_time": r.normalised_time,
                  "frame": r.frame, **rip_orientation_json(r)}
                 for r, tolerance in zip(model.rips, rip_tolerances(model), strict=True)],
        "segments": [{"start_rip": s.start_rip, "end_rip": s.end_rip, "normalisation": s.kind,
                      "duration_mean": s.duration_mean, "duration_std": s.duration_std,
                      "n_components": s.mixture.n_components} for s in model.segments],
        "calibration": None if model.calibration is None else {
            "training_scores": [float(v) for v in model.calibration.training_scores],
            "loo_scores": [float(v) for v in model.calibration.loo_scores]},
        "provenance": dict(model.provenance),
        "digest": model_to_dict(model)["digest"],
    }
