"""Export of synchronised pairs: rectified, cropped frame pairs written into a project (3.1)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from pipeline.errors import Cancelled, InputError
from pipeline.progress import CancelToken, ProgressCallback, report

from .footage import FootageStream
from .project import ProjectStore
from .sync_model import Match


@dataclass(frozen=True)
class ExportResult:
    """Pairs written into the project, and the requested frames that were not (and why)."""

    project: object  # annotations.project.Project after the export
    added: tuple[str, ...]
    skipped: tuple[tuple[int, str], ...]  # (left frame, reason)
    cancelled: bool = False


def pair_id_for(match: Match, prefix: str = "frame_") -> str:
    return f"{prefix}{match.left:06d}"


def export_pairs(
    project,
    left: FootageStream,
    right: FootageStream,
    matches: Sequence[Match],
    rectifier=None,
    prefix: str = "frame_",
    progress: ProgressCallback | None = None,
    cancel: CancelToken | None = None,
) -> ExportResult:
    """Write each matched (left, right) frame pair rectified and cropped into ``project``.

    ``rectifier`` defaults to a :class:`pipeline.preprocessing.Rectifier` of the
    project's footage calibration (``Project.footage_calibration``: the footage's own
    when recorded, else the project's). Each pair's source records both frame indices and
    timestamps. Pairs already in the project are skipped, as are unmatched
    frames. Cancelling stops between pairs; the pairs written so far stay in
    the (saved) project and ``cancelled`` is True.
    """
    from pipeline.preprocessing import Rectifier

    store = ProjectStore(project)
    if rectifier is None:
        rectifier = Rectifier(project.footage_calibration())
    w, h = rectifier.image_size
    for stream in (left, right):
        fw, fh = stream.index.frame_size
        if (fw, fh) != (w, h):
            raise InputError(
                f"{stream.index.name}: frames are {fw}x{fh} but the calibration is for "
                f"{w}x{h} images: use the calibration of this rig and resolution"
            )
    added: list[str] = []
    skipped: list[tuple[int, str]] = []
    total = max(1, len(matches))
    cancelled = False
    for n, match in enumerate(matches):
        try:
            report(
                progress,
                n / total,
                f"pair {n + 1}/{len(matches)}: left {match.left}, right {match.right}",
                cancel,
            )
        except Cancelled:
            cancelled = True
            break
        if not match.matched:
            skipped.append((match.left, f"no right frame ({match.status})"))
            continue
        pair_id = pair_id_for(match, prefix)
        if pair_id in project.pair_ids:
            skipped.append((match.left, f"pair {pair_id} is already in the project"))
            continue
        l_rect, r_rect = rectifier.rectify(
            np.asarray(left.frame(match.left)),
            np.asarray(right.frame(match.right)),
            left_name=f"{left.index.name} frame {match.left}",
            right_name=f"{right.index.name} frame {match.right}",
        )
        source = {
            "left_frame": match.left,
            "right_frame": match.right,
            "left_time": left.index.time_of(match.left),
            "right_time": right.index.time_of(match.right),
            "sync_status": match.status,
        }
        if math.isfinite(match.residual):
            source["sync_residual"] = round(match.residual, 4)
        if math.isfinite(match.margin) and match.margin < 1e5:
            source["sync_margin"] = round(match.margin, 3)
        project = store.add_pair(pair_id, l_rect, r_rect, source=source)
        added.append(pair_id)
    if not cancelled:
        report(progress, 1.0, f"exported {len(added)} pairs", None)
    return ExportResult(project, tuple(added), tuple(skipped), cancelled)
