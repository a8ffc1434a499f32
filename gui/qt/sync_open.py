"""Opening footage for the Sync pane: the stream index cache, the opening worker and the open
dialog."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from PySide6 import QtWidgets

from annotations.footage import FootageStream, open_stream
from annotations.footage_index import TruncatedVideoError, ViewRectification
from annotations.sync_model import SyncModel, fit_sync
from pipeline import locations
from pipeline.errors import InputError


def index_cache_dir(project_folder: Path | None) -> Path:
    """Where stream indexes are cached: in the project's footage folder, else the user cache."""
    if project_folder is not None:
        return Path(project_folder) / "footage" / "index"
    return locations.cache_dir() / "footage-index"


@dataclasses.dataclass(frozen=True)
class OpenedFootage:
    """What :func:`open_pair` returns: both streams and the images' proposal, or why a file is
    truncated."""

    left: FootageStream | None = None
    right: FootageStream | None = None
    proposal: SyncModel | None = None
    proposal_error: str = ""
    truncated: str = ""  # the truncation message: ask before opening what decodes


def open_pair(
    left: Path,
    right: Path,
    cache_dir: Path | None,
    allow_truncated: bool = False,
    calibration=None,
    progress=None,
    cancel=None,
) -> OpenedFootage:
    """Index both streams (worker side) and propose the frame matches from the images (no anchors).

    With the rig's ``calibration`` the images are compared rectified.
    """
    from pipeline.progress import sub_progress

    streams = []
    for k, (view, path) in enumerate((("left", left), ("right", right))):
        rectification = ViewRectification(calibration, view) if calibration is not None else None
        try:
            streams.append(
                open_stream(
                    path,
                    sub_progress(progress, 0.47 * k, 0.47 * (k + 1)),
                    cancel,
                    allow_truncated=allow_truncated,
                    index_cache_dir=cache_dir,
                    rectification=rectification,
                )
            )
        except TruncatedVideoError as exc:
            for stream in streams:
                stream.close()
            return OpenedFootage(truncated=str(exc))
    try:
        proposal = fit_sync(
            (),
            streams[0].index,
            streams[1].index,
            progress=sub_progress(progress, 0.94, 1.0),
            cancel=cancel,
        )
    except InputError as exc:
        return OpenedFootage(streams[0], streams[1], None, str(exc))
    return OpenedFootage(streams[0], streams[1], proposal)


class OpenFootageDialog(QtWidgets.QDialog):
    """Pick the left and right streams: video files or image-sequence folders."""

    def __init__(self, parent: QtWidgets.QWidget | None, start: Path | None = None):
        super().__init__(parent)
        self.setWindowTitle("Open footage")
        self.setMinimumWidth(560)
        self.fields: dict[str, QtWidgets.QLineEdit] = {}
        grid = QtWidgets.QGridLayout(self)
        grid.addWidget(
            QtWidgets.QLabel(
                "A video file (any container OpenCV reads) or a folder of images per stream."
            ),
            0,
            0,
            1,
            4,
        )
        for row, view in enumerate(("left", "right"), start=1):
            field = QtWidgets.QLineEdit()
            grid.addWidget(QtWidgets.QLabel(view.capitalize()), row, 0)
            grid.addWidget(field, row, 1)
            file_button = QtWidgets.QPushButton("File…")
            folder_button = QtWidgets.QPushButton("Folder…")
            file_button.clicked.connect(lambda _=False, v=view: self._pick(v, folder=False))
            folder_button.clicked.connect(lambda _=False, v=view: self._pick(v, folder=True))
            grid.addWidget(file_button, row, 2)
            grid.addWidget(folder_button, row, 3)
            self.fields[view] = field
        self.start = start
        buttons = QtWidgets.QDialogButtonBox(
            QtWidgets.QDialogButtonBox.StandardButton.Open
            | QtWidgets.QDialogButtonBox.StandardButton.Cancel
        )
        buttons.accepted.connect(self.accept)
        buttons.rejected.connect(self.reject)
        grid.addWidget(buttons, 3, 0, 1, 4)

    def _pick(self, view: str, folder: bool) -> None:
        start = str(self.start or Path.home())
        if folder:
            path = QtWidgets.QFileDialog.getExistingDirectory(self, f"{view} image folder", start)
        else:
            path, _ = QtWidgets.QFileDialog.getOpenFileName(
                self,
                f"{view} video",
                start,
                "Videos (*.avi *.mp4 *.mov *.mkv *.webm *.m4v *.mpg *.mts);;All files (*)",
            )
        if path:
            self.fields[view].setText(path)
            self.start = Path(path).parent

    def paths(self) -> tuple[Path, Path]:
        return Path(self.fields["left"].text().strip()), Path(self.fields["right"].text().strip())


# ----------------------------------------------------------------------------------- the pane
