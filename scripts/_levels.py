"""The certified level of a scenario for the report scripts: read from a ``roa.json`` or
``certify.json`` passed in, or computed here at a stated budget -- never typed in.

Computed, it is exactly what ``auv-lmpc roa NAME --samples 0 --certificate-boxes B
--certificate-seconds S`` writes as ``rho_certified`` (the same sampled estimate, seed 0,
then the certificate seeded with its worst point: :func:`auv_lmpc.roa.estimate_region`, which
``roa`` runs, with no simulated starts).
With a box budget reached well before the time budget the level does not depend on the
machine (the box count is what reproduces); the default, 12,000 boxes with 3,600 s, is the
budget of ``docs/theory.md`` §7.4. Imported by the scripts beside it (``python
scripts/NAME.py`` puts this folder on ``sys.path``).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from auv_lmpc.roa import ROASettings, certificate_summary, estimate_region

BOXES = 12_000
"""Default box budget of a level computed here (that of docs/theory.md §7.4)."""
SECONDS = 3600.0
"""Default time budget (s): large, so that the box budget decides."""


def add_level_options(parser: argparse.ArgumentParser) -> None:
    """The options every report script takes to find its levels."""
    parser.add_argument(
        "--roa",
        default=None,
        help="roa.json or certify.json to read the certified level from; may contain {name}"
        " for the scenario (e.g. runs/evidence/roa-{name}/roa.json). Default: compute it.",
    )
    parser.add_argument(
        "--certificate-boxes", type=int, default=BOXES, help="box budget of a computed level"
    )
    parser.add_argument(
        "--certificate-seconds", type=float, default=SECONDS, help="time budget (s), likewise"
    )


def certified_level(name: str, args: argparse.Namespace) -> dict[str, Any]:
    """``{"rho_cert", "rho_estimate", "source", "certificate"}`` of scenario ``name``: from
    the file ``args.roa`` (``{name}`` substituted) if given, else computed at the budget of
    ``args``. Raises ``SystemExit`` if the file holds no certified level."""
    if args.roa is not None:
        path = Path(str(args.roa).format(name=name))
        data = json.loads(path.read_text(encoding="utf-8"))
        level = data.get("level", data)  # certify.json nests it under "level"
        if data.get("scenario") not in (None, name):
            raise SystemExit(f"{path}: written for scenario {data.get('scenario')!r}, not {name!r}")
        if not level.get("rho_certified"):
            raise SystemExit(
                f"{path}: no certified level (rho_certified is {level.get('rho_certified')})"
            )
        return {
            "rho_cert": float(level["rho_certified"]),
            "rho_estimate": float(level.get("rho_estimate", level.get("rho"))),
            "source": str(path),
            "certificate": level.get("certificate"),
        }
    from auv_lmpc.scenario import load_scenario

    settings = ROASettings(
        samples=0,
        certificate_boxes=args.certificate_boxes,
        certificate_seconds=args.certificate_seconds,
    )
    region = estimate_region(load_scenario(name), settings)  # roa's own path, no starts
    estimate, cert, note = region.level, region.certified, region.certificate_note
    summary = certificate_summary(cert, note, estimate)
    if not summary.get("rho_certified"):
        why = note or f"none within {args.certificate_boxes} boxes; give it more"
        raise SystemExit(f"{name}: the certificate proved no level ({why})")
    return {
        "rho_cert": float(summary["rho_certified"]),
        "rho_estimate": float(estimate.rho),
        "source": f"computed: auv-lmpc roa {name} --samples 0 --certificate-boxes"
        f" {args.certificate_boxes} --certificate-seconds {args.certificate_seconds:g}",
        "certificate": summary["certificate"],
    }
