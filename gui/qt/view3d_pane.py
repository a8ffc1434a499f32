"""The 3D pane: the detected lines' point cloud (Figure 101) coloured by depth, the cameras marked.

Points and colours are :func:`pipeline.outputs.line_points` of the current
pair's final lines (metres, left-camera coordinates: x right, y down, z
forward; drawn with up as up). The truth (toggled with T) is drawn beside
them: the points of lines marked in both views (stereo truth, issue 21) and,
in generated projects, the exact depth's points; a legend says which colour
is which. Each line's fitted 3D model
(:mod:`pipeline.line_model`) is drawn over it as a curve, white, with its
95 % depth band as two thin curves moved along the viewing rays; lines whose
depth is flagged unreliable are magenta (dashed in the projections), and
the list under the view gives each line's distance ("2.31 m +- 0.08", a
range for flagged ones, with the reason) and, in generated projects, its
error against the true depth. Where an OpenGL context can be made the cloud
is a rotatable :class:`pyqtgraph.opengl.GLViewWidget`; elsewhere (software
rendering, remote sessions) a top view (x-z) and a side view (z-height).
Export PLY writes :func:`pipeline.outputs.write_point_cloud`; "Open in Open3D"
starts Open3D's own viewer in a separate process (:mod:`gui.qt.open3d_viewer`).
Without a pipeline result of this session the pane draws the same from the
shown run's ``<run>/<pair>/lines.json`` (:func:`pipeline.outputs.stored_lines`: its centre
pairs and disparities, its 3D models, flags and intervals), read when the
pair is shown and cached per run, pair and file stamp.
"""

from __future__ import annotations

import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyqtgraph as pg
from PySide6 import QtCore, QtGui, QtWidgets

from pipeline.errors import CatenaryError, FileFormatError
from pipeline.outputs import (
    StoredLine,
    curve_points,
    line_points,
    read_lines_json,
    stored_lines,
    write_point_cloud,
)
from pipeline.overlays import colormap, depth_range_m

from .dialogs import show_error
from .document import ProjectDocument
from .image_view import ColourBar


def opengl_available() -> bool:
    """Whether this session can make a current OpenGL context (false on the offscreen platform)."""
    if QtGui.QGuiApplication.platformName() in ("offscreen", "minimal"):
        return False
    try:
        import pyqtgraph.opengl  # noqa: F401  (needs PyOpenGL)
    except ImportError:
        return False
    context = QtGui.QOpenGLContext()
    if not context.create():
        return False
    surface = QtGui.QOffscreenSurface()
    surface.create()
    ok = context.makeCurrent(surface)
    if ok:
        context.doneCurrent()
    return bool(ok)


TRUSTED_RGBA = (1.0, 1.0, 1.0, 1.0)
TRUTH_RGBA = {"stereo": (0.2, 0.85, 1.0, 0.9), "exact": (1.0, 0.6, 0.1, 0.9)}
"""Truth points: from lines marked in both views (issue 21), from a generated pair's exact depth."""
TRUTH_WORDS = {
    "stereo": "stereo truth (marked in both views)",
    "exact": "exact depth (generated pair)",
}
FLAGGED_RGBA = (1.0, 0.25, 1.0, 1.0)
BAND_ALPHA = 0.45


def model_curves(lines, count: int = 120) -> list[dict]:
    """Per line with a 3D model: its curve (m), the near and far edges of its 95 % band, flagged or
    not.

    The band moves each model point along its viewing ray by the interval's
    share of the nearest distance (``Z = f B / d``: depth errors lie along
    the rays); an unbounded far edge is left out.
    """
    out = []
    for line in lines:
        model = getattr(line, "model", None)
        if model is None:
            continue
        curve = model.points(count)
        lo, hi = model.nearest_interval_m
        near = curve * (lo / model.nearest_m)
        far = curve * (hi / model.nearest_m) if np.isfinite(hi) else None
        out.append(
            {
                "id": line.id,
                "curve": curve,
                "near": near,
                "far": far,
                "flagged": bool(model.flags),
                "label": model.label(),
                "flags": model.flags,
            }
        )
    return out


@dataclass(frozen=True)
class StoredFrame:
    """The camera frame of a stored run's lines: the calibration's Q for the file's crop."""

    Q: np.ndarray
    unit: str
    baseline: float


@dataclass(frozen=True)
class StoredRun:
    """A pair's lines from run ``run``'s lines JSON (``path``), drawn like a pipeline result."""

    run: str
    path: Path
    lines: tuple[StoredLine, ...]
    preprocessing: StoredFrame


def display_xyz(points: np.ndarray) -> np.ndarray:
    """Camera coordinates (x right, y down, z forward) to display ones (x right, y forward, z
    up)."""
    points = np.asarray(points, np.float64).reshape(-1, 3)
    return np.stack([points[:, 0], points[:, 2], -points[:, 1]], axis=1)


class GLCloud(QtWidgets.QWidget):
    """The rotatable view: the cloud, a ground grid and the two cameras."""

    def __init__(self, parent: QtWidgets.QWidget | None = None):
        super().__init__(parent)
        import pyqtgraph.opengl as gl

        self.gl = gl
        self.widget = gl.GLViewWidget()
        self.widget.setBackgroundColor("#202124")
        self.widget.setCameraPosition(distance=8.0, elevation=18, azimuth=-110)
        self.grid = gl.GLGridItem()
        self.grid.setSize(20, 20)
        self.grid.setSpacing(1, 1)
        self.widget.addItem(self.grid)
        self.scatter = gl.GLScatterPlotItem(
            pos=np.zeros((0, 3)), size=3.0, pxMode=True, glOptions="translucent"
        )
        self.widget.addItem(self.scatter)
        self.cameras: list = []
        self.curves: list = []
        self.truth: list = []
        layout = QtWidgets.QVBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        layout.addWidget(self.widget)

    def set_cloud(
        self,
        points: np.ndarray,
        colours: np.ndarray,
        baseline_m: float,
        curves: list[dict] = (),
        truth: dict | None = None,
    ) -> None:
        pos = display_xyz(points)
        rgba = (
            np.concatenate([colours, np.ones((len(colours), 1))], axis=1)
            if len(colours)
            else np.zeros((0, 4))
        )
        self.scatter.setData(pos=pos, color=rgba)
        for item in self.cameras + self.curves + self.truth:
            self.widget.removeItem(item)
        self.truth = [
            self.gl.GLScatterPlotItem(
                pos=display_xyz(xyz),
                color=TRUTH_RGBA[kind],
                size=3.0,
                pxMode=True,
                glOptions="translucent",
            )
            for kind, xyz in (truth or {}).items()
        ]
        for item in self.truth:
            self.widget.addItem(item)
        if truth:  # frame the detections and the truth together
            pos = np.concatenate([pos, *(display_xyz(xyz) for xyz in truth.values())])
        self.cameras = [
            self._camera(0.0, (1.0, 1.0, 1.0, 1.0)),
            self._camera(baseline_m, (0.6, 0.6, 0.6, 1.0)),
        ]
        self.curves = []
        for c in curves:
            colour = FLAGGED_RGBA if c["flagged"] else TRUSTED_RGBA
            self.curves.append(
                self.gl.GLLinePlotItem(
                    pos=display_xyz(c["curve"]), color=colour, width=3, antialias=True
                )
            )
            for edge in (c["near"], c["far"]):
                if edge is not None:
                    self.curves.append(
                        self.gl.GLLinePlotItem(
                            pos=display_xyz(edge),
                            color=colour[:3] + (BAND_ALPHA,),
                            width=1,
                            antialias=True,
                            glOptions="translucent",
                        )
                    )
        for item in self.cameras + self.curves:
            self.widget.addItem(item)
        if len(pos):
            far = np.percentile(pos, 95, axis=0)
            near = np.percentile(pos, 5, axis=0)
            centre = (np.minimum(near, 0.0) + np.maximum(far, 0.0)) / 2  # the cloud and the cameras
            extent = float(np.max(np.maximum(far, 0.0) - np.minimum(near, 0.0)))
            size = max(2.0, float(np.ceil(extent * 1.2)))
            self.grid.setSize(size * 2, size * 2)
            self.grid.setSpacing(*(max(0.25, round(size / 20, 2)),) * 2)
            self.widget.opts["center"] = QtGui.QVector3D(*centre)
            self.widget.setCameraPosition(distance=extent * 1.5 + 0.5)

    def _camera(self, x: float, colour) -> object:
        """A small pyramid at the camera centre looking along +y (display), for scale."""
        s = 0.15
        apex = np.array([x, 0.0, 0.0])
        corners = [
            apex + np.array([dx * s, 2 * s, dz * s * 0.75])
            for dx, dz in ((-1, -1), (1, -1), (1, 1), (-1, 1))
        ]
        segments = []
        for c in corners:
            segments += [apex, c]
        for a, b in zip(corners, corners[1:] + corners[:1], strict=True):
            segments += [a, b]
        return self.gl.GLLinePlotItem(pos=np.array(segments), color=colour, width=2, mode="lines")


class ProjectionCloud(QtWidgets.QWidget):
    """Without OpenGL: top view (x against depth) and side view (depth against height)."""

    def __init__(self, parent: QtWidgets.QWidget | None = None):
        super().__init__(parent)
        self.top = pg.PlotWidget(title="Top view")
        self.side = pg.PlotWidget(title="Side view")
        for plot, (bottom, left) in (
            (self.top, ("x (m, right)", "depth z (m)")),
            (self.side, ("depth z (m)", "height (m, up)")),
        ):
            plot.setBackground("#202124")
            plot.setAspectLocked(True)
            plot.showGrid(x=True, y=True, alpha=0.25)
            plot.setLabel("bottom", bottom)
            plot.setLabel("left", left)
        self.top_points = pg.ScatterPlotItem(size=3, pen=None)
        self.side_points = pg.ScatterPlotItem(size=3, pen=None)
        self.top_cameras = pg.ScatterPlotItem(
            size=14, symbol="t1", pen=pg.mkPen("w"), brush=pg.mkBrush("#ffffff")
        )
        self.side_cameras = pg.ScatterPlotItem(
            size=14, symbol="t2", pen=pg.mkPen("w"), brush=pg.mkBrush("#ffffff")
        )
        self.top.addItem(self.top_points)
        self.top.addItem(self.top_cameras)
        self.side.addItem(self.side_points)
        self.side.addItem(self.side_cameras)
        self.curve_items: list = []
        self.truth_items: list = []
        self.note = QtWidgets.QLabel(
            "No OpenGL here: two projections instead of the rotatable view. "
            "Triangles mark the cameras."
        )
        self.note.setStyleSheet("color: gray")
        layout = QtWidgets.QVBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        row = QtWidgets.QHBoxLayout()
        row.addWidget(self.top)
        row.addWidget(self.side)
        layout.addLayout(row, 1)
        layout.addWidget(self.note)

    def set_cloud(
        self,
        points: np.ndarray,
        colours: np.ndarray,
        baseline_m: float,
        curves: list[dict] = (),
        truth: dict | None = None,
    ) -> None:
        pos = display_xyz(points)
        brushes = [pg.mkBrush(*(np.asarray(c) * 255).astype(int)) for c in colours]
        self.top_points.setData(pos[:, 0], pos[:, 1], brush=brushes)
        self.side_points.setData(pos[:, 1], pos[:, 2], brush=brushes)
        for plot, item in self.curve_items + self.truth_items:
            plot.removeItem(item)
        self.curve_items, self.truth_items = [], []
        for kind, xyz in (truth or {}).items():
            xyz = display_xyz(xyz)
            brush = pg.mkBrush(*(int(v * 255) for v in TRUTH_RGBA[kind][:3]), 170)
            for plot, (a, b) in ((self.top, (0, 1)), (self.side, (1, 2))):
                item = pg.ScatterPlotItem(xyz[:, a], xyz[:, b], size=2, pen=None, brush=brush)
                plot.addItem(item)
                self.truth_items.append((plot, item))
        for c in curves:
            colour = tuple(
                int(v * 255) for v in (FLAGGED_RGBA if c["flagged"] else TRUSTED_RGBA)[:3]
            )
            style = QtCore.Qt.PenStyle.DashLine if c["flagged"] else QtCore.Qt.PenStyle.SolidLine
            for key, width, alpha in (("curve", 2.5, 255), ("near", 1.0, 140), ("far", 1.0, 140)):
                if c[key] is None:
                    continue
                xyz = display_xyz(c[key])
                pen = pg.mkPen(colour + (alpha,), width=width, style=style)
                for plot, (a, b) in ((self.top, (0, 1)), (self.side, (1, 2))):
                    item = pg.PlotDataItem(xyz[:, a], xyz[:, b], pen=pen)
                    plot.addItem(item)
                    self.curve_items.append((plot, item))
        self.top_cameras.setData([0.0, baseline_m], [0.0, 0.0])
        self.side_cameras.setData([0.0], [0.0])
        for plot in (self.top, self.side):
            plot.autoRange()


class View3DPane(QtWidgets.QWidget):
    """The current pair's detected lines in 3D."""

    message = QtCore.Signal(str)

    def __init__(self, document: ProjectDocument, parent: QtWidgets.QWidget | None = None):
        super().__init__(parent)
        self.document = document
        self.points = np.zeros((0, 3))
        self.colours = np.zeros((0, 3))
        self.cloud: GLCloud | ProjectionCloud | None = None
        self._processes: list[QtCore.QProcess] = []

        self.export_button = QtWidgets.QPushButton(
            "Export PLY…", toolTip="Write this pair's line points as a PLY file"
        )
        self.open3d_button = QtWidgets.QPushButton(
            "Open in Open3D", toolTip="Open the cloud in Open3D's viewer (a separate window)"
        )
        self.export_button.clicked.connect(self.export_ply_dialog)
        self.open3d_button.clicked.connect(self.open_in_open3d)
        self.truth_check = QtWidgets.QCheckBox("Truth (T)")
        self.truth_check.setChecked(True)
        self.truth_check.setToolTip(
            "Show the true 3D points: lines marked in both views (stereo truth) and, "
            "in generated projects, the exact depth"
        )
        self.truth_check.toggled.connect(lambda _on: self.refresh())
        shortcut = QtGui.QShortcut(QtGui.QKeySequence("T"), self)
        shortcut.setContext(QtCore.Qt.ShortcutContext.WidgetWithChildrenShortcut)
        shortcut.activated.connect(self.truth_check.toggle)
        self.legend = QtWidgets.QLabel()
        self.legend.setTextFormat(QtCore.Qt.TextFormat.RichText)
        self.legend.setWordWrap(True)
        self.info = QtWidgets.QLabel()
        self.info.setWordWrap(True)
        self.info.setSizePolicy(
            QtWidgets.QSizePolicy.Policy.Ignored, QtWidgets.QSizePolicy.Policy.Preferred
        )
        top = QtWidgets.QHBoxLayout()
        top.addWidget(self.export_button)
        top.addWidget(self.open3d_button)
        top.addWidget(self.truth_check)
        top.addWidget(self.info, 1)
        self.holder = QtWidgets.QVBoxLayout()
        self.colour_bar = ColourBar()
        self.colour_bar.set_scale(None)
        self.distances = QtWidgets.QLabel()
        self.distances.setWordWrap(True)
        self.distances.setTextFormat(QtCore.Qt.TextFormat.RichText)
        layout = QtWidgets.QVBoxLayout(self)
        layout.setContentsMargins(4, 4, 4, 4)
        layout.addLayout(top)
        layout.addLayout(self.holder, 1)
        layout.addWidget(self.legend)
        layout.addWidget(self.distances)
        layout.addWidget(self.colour_bar)
        self.curves: list[dict] = []
        self.truth: dict[str, np.ndarray] = {}
        self._truth_cache: dict[
            str, tuple[tuple, dict, dict]
        ] = {}  # pair -> (key, truth points, errors)
        self._stored_cache: tuple[tuple, StoredRun | str] | None = None
        self.source = None  # the pipeline result or StoredRun drawn
        document.currentPairChanged.connect(lambda _: self.refresh())
        document.resultChanged.connect(
            lambda pair_id: self.refresh() if pair_id == document.current_pair else None
        )
        document.runChanged.connect(lambda _name: self.refresh())

    def shortcuts(self) -> list[tuple[str, str]]:
        """This pane's keys, for Help > Keyboard shortcuts."""
        return [("T", "show / hide the truth points")]

    def _ensure_view(self) -> None:
        if self.cloud is None:
            self.cloud = GLCloud() if opengl_available() else ProjectionCloud()
            self.holder.addWidget(self.cloud)

    def showEvent(self, event: QtGui.QShowEvent) -> None:
        super().showEvent(event)
        self._ensure_view()
        self.refresh()

    def refresh(self) -> None:
        pair_id = self.document.current_pair
        result = self.document.results.get(pair_id) if pair_id else None
        problem = ""
        if result is None and pair_id:
            stored = self._stored(pair_id)
            if isinstance(stored, str):
                problem = stored + " "
            else:
                result = stored
        self.source = result
        truth, errors = self._truth(pair_id, result) if pair_id else ({}, {})
        self.truth = truth if self.truth_check.isChecked() else {}
        truth_text = "".join(
            f" {len(xyz)} true points from the {TRUTH_WORDS[k]}." for k, xyz in self.truth.items()
        )
        if result is None:
            self.points, self.colours = np.zeros((0, 3)), np.zeros((0, 3))
            self.curves = []
            self.info.setText(
                problem + "No result for this pair yet: run the pipeline on it (F5)." + truth_text
            )
            self.colour_bar.set_scale(None)
        else:
            lo, hi = depth_range_m(result.lines)
            self.points, self.colours = line_points(result.lines, result.preprocessing, (lo, hi))
            self.curves = model_curves(result.lines)
            for c in self.curves:
                if c["id"] in errors:
                    c["truth"] = errors[c["id"]].describe()
            origin = (
                f" From the stored run {result.run!r} ({result.path.name})."
                if isinstance(result, StoredRun)
                else ""
            )
            self.info.setText(
                f"{pair_id}: {len(result.lines)} energy line(s), {len(self.points)} points "
                f"(Figure 101).{origin} The white pyramid is the left camera, the grey one the "
                "right."
                + " Drag to rotate, wheel to zoom." * isinstance(self.cloud, GLCloud)
                + truth_text
            )
            self.colour_bar.set_scale(
                colormap(np.linspace(lo, hi, 256), lo, hi, reverse=True),
                lo,
                hi,
                "depth (m), as in the Final lines view",
            )
        self.legend.setText(
            legend_text(bool(len(self.points)), bool(self.curves), tuple(self.truth))
        )
        self.distances.setText(distance_list(self.curves))
        self.export_button.setEnabled(len(self.points) > 0)
        self.open3d_button.setEnabled(len(self.points) > 0)
        if self.cloud is not None:
            self.cloud.set_cloud(
                self.points, self.colours, self._baseline_m(result), self.curves, self.truth
            )

    def _stored(self, pair_id: str) -> StoredRun | str | None:
        """The shown run's lines of ``pair_id`` from its lines JSON, a message when that file cannot
        be read, None without one; cached per (run, pair, file stamp)."""
        from annotations.depth_scoring import LINES_FILE
        from annotations.run_records import run_folder

        doc = self.document
        if doc.project is None or pair_id in doc.run_errors:
            return None
        try:
            path = run_folder(doc.project, doc.run_name) / pair_id / LINES_FILE
            stat = path.stat()
        except (CatenaryError, OSError):
            return None
        key = (doc.run_name, pair_id, str(path), stat.st_mtime_ns, stat.st_size)
        if self._stored_cache is not None and self._stored_cache[0] == key:
            return self._stored_cache[1]
        stored: StoredRun | str
        try:
            lines_doc = read_lines_json(path)
            if not lines_doc.get("stereo"):
                raise FileFormatError(path, "has no depth (a monocular run)")
            calibration = doc.calibration()
            offset = lines_doc.get("crop_offset") or calibration.crop_offset
            stored = StoredRun(
                doc.run_name,
                path,
                stored_lines(lines_doc, path),
                StoredFrame(
                    calibration.cropped_Q((int(offset[0]), int(offset[1]))),
                    calibration.unit,
                    calibration.baseline,
                ),
            )
        except (CatenaryError, TypeError, ValueError, IndexError) as exc:
            stored = f"The stored run's lines cannot be drawn: {exc}."
            self.message.emit(stored)
        self._stored_cache = (key, stored)  # the current pair only: bounded memory
        return stored

    def _truth(self, pair_id: str, result) -> tuple[dict, dict]:
        """The pair's true 3D points by kind and, with a result (or StoredRun), each line's error
        against the exact depth
        (:mod:`annotations.depth_errors`); cached until the result, the truth or the truth file
        change."""
        from annotations.depth_errors import (
            exact_truth_points,
            line_depth_errors,
            truth_depth,
        )
        from annotations.depth_scoring import stereo_truth_points
        from pipeline.calibration import length_in_cm
        from pipeline.depth import max_disparity_for

        doc = self.document
        if doc.folder is None or doc.project is None:
            return {}, {}
        npz = doc.folder / "synthetic" / f"{pair_id}_truth.npz"
        try:
            stamp = npz.stat().st_mtime_ns
        except OSError:
            stamp = None
        try:
            stereo = doc.truth(pair_id)
        except CatenaryError:
            stereo = None
        key = (id(result), stamp, id(stereo))
        cached = self._truth_cache.get(pair_id)
        if cached is not None and cached[0] == key:
            return cached[1], cached[2]
        points, errors = {}, {}
        try:
            if result is not None:
                Q, unit = result.preprocessing.Q, result.preprocessing.unit
            elif doc.project.pair(pair_id).rectified:
                calibration = doc.calibration()
                Q, unit = calibration.cropped_Q(), calibration.unit
            else:
                return {}, {}
            if stereo is not None and stereo.has_stereo:
                dmax = max_disparity_for(Q, unit, 1.0, stereo.image_size[0])
                points["stereo"] = stereo_truth_points(
                    stereo, Q, dmax, length_in_cm(1.0, unit) / 100.0
                )
            exact = truth_depth(doc.folder, pair_id) if stamp is not None else None
            if exact is not None:
                points["exact"] = exact_truth_points(*exact, Q)
                if result is not None:
                    errors = {e.line_id: e for e in line_depth_errors(result.lines, *exact, Q)}
        except CatenaryError as exc:
            self.message.emit(f"No truth in 3D: {exc}")
        # the dense exact points first, the sparser stereo truth drawn over them
        points = {k: points[k] for k in ("exact", "stereo") if k in points and len(points[k])}
        self._truth_cache = {
            pair_id: (key, points, errors)
        }  # the current pair only: bounded memory
        return points, errors

    @staticmethod
    def _baseline_m(result) -> float:
        if result is None:
            return 0.0
        from pipeline.calibration import length_in_cm

        pre = result.preprocessing
        try:
            return length_in_cm(float(pre.baseline), pre.unit) / 100.0
        except CatenaryError:
            return 0.0

    def export_ply(self, path: str | Path) -> Path:
        """The cloud and the fitted curves (:func:`pipeline.outputs.curve_points`), as the CLI
        writes them."""
        source = self.source
        curve, curve_colours = curve_points(source.lines if source is not None else ())
        return write_point_cloud(
            path,
            np.concatenate([self.points, curve]),
            np.concatenate([self.colours, curve_colours]),
        )

    def export_ply_dialog(self) -> None:
        if not len(self.points):
            show_error(
                self, "Nothing to export", "There are no detected lines in 3D on this pair yet."
            )
            return
        start = (
            (self.document.folder / f"{self.document.current_pair}_lines.ply")
            if self.document.folder
            else Path.home()
        )
        path, _ = QtWidgets.QFileDialog.getSaveFileName(
            self, "Export PLY", str(start), "PLY point cloud (*.ply)"
        )
        if path:
            try:
                self.export_ply(path)
            except (CatenaryError, OSError) as exc:
                show_error(self, "Cannot write the PLY file", exc)
                return
            self.message.emit(f"Wrote {path}")

    def open_in_open3d(self) -> None:
        """Write the cloud to a temporary PLY and open it in Open3D's viewer, in its own process."""
        if not len(self.points):
            return
        folder = Path(tempfile.gettempdir()) / "catenary"
        try:
            path = self.export_ply(folder / f"{self.document.current_pair}_lines.ply")
        except (CatenaryError, OSError) as exc:
            show_error(self, "Cannot write the PLY file", exc)
            return
        process = QtCore.QProcess(self)
        process.setProcessChannelMode(QtCore.QProcess.ProcessChannelMode.MergedChannels)
        process.finished.connect(lambda code, _status, p=process: self._viewer_done(p, code))
        process.errorOccurred.connect(lambda _error, p=process: self._viewer_done(p, -1))
        self._processes.append(process)
        process.start(sys.executable, ["-m", "gui.qt.open3d_viewer", str(path)])
        self.message.emit("Opening Open3D's viewer…")

    def _viewer_done(self, process: QtCore.QProcess, code: int) -> None:
        if process not in self._processes:
            return
        self._processes.remove(process)
        if code != 0:
            output = bytes(process.readAll()).decode("utf-8", "replace").strip().splitlines()
            show_error(
                self,
                "Open3D's viewer could not start",
                (output[-1] if output else "the viewer process failed")
                + "\n\nThe PLY file can still be exported and opened in any point cloud viewer.",
            )

    def shutdown(self) -> None:
        """End Open3D viewers still open (the app is closing): ask them to stop, then kill any that
        linger."""
        for process in list(self._processes):
            process.finished.disconnect()
            process.errorOccurred.disconnect()
            if process.state() != QtCore.QProcess.ProcessState.NotRunning:
                process.terminate()
                if not process.waitForFinished(2000):
                    process.kill()
                    process.waitForFinished(1000)
        self._processes.clear()


def legend_text(points: bool, curves: bool, truth: tuple[str, ...]) -> str:
    """What each colour of the view means, as rich text (only what is drawn)."""

    def swatch(rgb, text):
        return (
            f"<span style='color:rgb{tuple(int(v * 255) for v in rgb[:3])}'>&#9679;</span> {text}"
        )

    items = ["detected line points, coloured by depth (bar below)"] if points else []
    if curves:
        items += [
            swatch(TRUSTED_RGBA, "fitted curve (trusted depth), thin: 95 % band"),
            swatch(FLAGGED_RGBA, "fitted curve, depth unreliable"),
        ]
    items += [swatch(TRUTH_RGBA[k], TRUTH_WORDS[k]) for k in truth]
    return " &nbsp;·&nbsp; ".join(items)


def distance_list(curves: list[dict]) -> str:
    """The lines' distances as rich text: trusted ones plain, flagged ones magenta with their
    reasons."""
    if not curves:
        return ""
    items = []
    for c in curves:
        truth = f" [{c['truth']}]" if c.get("truth") else ""
        if c["flagged"]:
            items.append(
                f"<span style='color:#ff40ff'>line {c['id']}: {c['label']}{truth} "
                f"(depth unreliable: {'; '.join(c['flags'])})</span>"
            )
        else:
            items.append(f"line {c['id']}: {c['label']}{truth}")
    return "Nearest distance, 95 % interval: " + " &nbsp;·&nbsp; ".join(items)
