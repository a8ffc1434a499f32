"""The 3D pane: the detected lines' point cloud (Figure 101) coloured by depth, the cameras marked.

Points and colours are :func:`pipeline.outputs.line_points` of the current
pair's final lines (metres, left-camera coordinates: x right, y down, z
forward; drawn with up as up). Each line's fitted 3D model
(:mod:`pipeline.line_model`) is drawn over it as a curve, white, with its
95 % depth band as two thin curves moved along the viewing rays; lines whose
depth is flagged unreliable are magenta (dashed in the projections), and
the list under the view gives each line's distance ("2.31 m +- 0.08", a
range for flagged ones, with the reason) and, in generated projects, its
error against the true depth. Where an OpenGL context can be made the cloud
is a rotatable :class:`pyqtgraph.opengl.GLViewWidget`; elsewhere (software
rendering, remote sessions) a top view (x-z) and a side view (z-height).
Export PLY writes :func:`pipeline.outputs.write_point_cloud`; "Open in Open3D"
starts Open3D's own viewer in a separate process (:mod:`gui.open3d_viewer`).
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import numpy as np
import pyqtgraph as pg
from PySide6 import QtCore, QtGui, QtWidgets

from pipeline.errors import CatenaryError
from pipeline.outputs import curve_points, line_points, write_point_cloud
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
FLAGGED_RGBA = (1.0, 0.25, 1.0, 1.0)
BAND_ALPHA = 0.45


def model_curves(lines, count: int = 120) -> list[dict]:
    """Per line with a 3D model: its curve (m), the near and far edges of its 95 % band, flagged or not.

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
        out.append({"id": line.id, "curve": curve, "near": near, "far": far, "flagged": bool(model.flags),
                    "label": model.label(), "flags": model.flags})
    return out


def display_xyz(points: np.ndarray) -> np.ndarray:
    """Camera coordinates (x right, y down, z forward) to display ones (x right, y forward, z up)."""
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
        self.scatter = gl.GLScatterPlotItem(pos=np.zeros((0, 3)), size=3.0, pxMode=True, glOptions="translucent")
        self.widget.addItem(self.scatter)
        self.cameras: list = []
        self.curves: list = []
        layout = QtWidgets.QVBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        layout.addWidget(self.widget)

    def set_cloud(self, points: np.ndarray, colours: np.ndarray, baseline_m: float,
                  curves: list[dict] = ()) -> None:
        pos = display_xyz(points)
        rgba = np.concatenate([colours, np.ones((len(colours), 1))], axis=1) if len(colours) else np.zeros((0, 4))
        self.scatter.setData(pos=pos, color=rgba)
        for item in self.cameras + self.curves:
            self.widget.removeItem(item)
        self.cameras = [self._camera(0.0, (1.0, 1.0, 1.0, 1.0)), self._camera(baseline_m, (0.6, 0.6, 0.6, 1.0))]
        self.curves = []
        for c in curves:
            colour = FLAGGED_RGBA if c["flagged"] else TRUSTED_RGBA
            self.curves.append(self.gl.GLLinePlotItem(pos=display_xyz(c["curve"]), color=colour, width=3,
                                                      antialias=True))
            for edge in (c["near"], c["far"]):
                if edge is not None:
                    self.curves.append(self.gl.GLLinePlotItem(
                        pos=display_xyz(edge), color=colour[:3] + (BAND_ALPHA,), width=1, antialias=True,
                        glOptions="translucent"))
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
        corners = [apex + np.array([dx * s, 2 * s, dz * s * 0.75]) for dx, dz in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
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
        for plot, (bottom, left) in ((self.top, ("x (m, right)", "depth z (m)")),
                                     (self.side, ("depth z (m)", "height (m, up)"))):
            plot.setBackground("#202124")
            plot.setAspectLocked(True)
            plot.showGrid(x=True, y=True, alpha=0.25)
            plot.setLabel("bottom", bottom)
            plot.setLabel("left", left)
        self.top_points = pg.ScatterPlotItem(size=3, pen=None)
        self.side_points = pg.ScatterPlotItem(size=3, pen=None)
        self.top_cameras = pg.ScatterPlotItem(size=14, symbol="t1", pen=pg.mkPen("w"), brush=pg.mkBrush("#ffffff"))
        self.side_cameras = pg.ScatterPlotItem(size=14, symbol="t2", pen=pg.mkPen("w"), brush=pg.mkBrush("#ffffff"))
        self.top.addItem(self.top_points)
        self.top.addItem(self.top_cameras)
        self.side.addItem(self.side_points)
        self.side.addItem(self.side_cameras)
        self.curve_items: list = []
        self.note = QtWidgets.QLabel("No OpenGL here: two projections instead of the rotatable view. "
                                     "Triangles mark the cameras.")
        self.note.setStyleSheet("color: gray")
        layout = QtWidgets.QVBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        row = QtWidgets.QHBoxLayout()
        row.addWidget(self.top)
        row.addWidget(self.side)
        layout.addLayout(row, 1)
        layout.addWidget(self.note)

    def set_cloud(self, points: np.ndarray, colours: np.ndarray, baseline_m: float,
                  curves: list[dict] = ()) -> None:
        pos = display_xyz(points)
        brushes = [pg.mkBrush(*(np.asarray(c) * 255).astype(int)) for c in colours]
        self.top_points.setData(pos[:, 0], pos[:, 1], brush=brushes)
        self.side_points.setData(pos[:, 1], pos[:, 2], brush=brushes)
        for plot, item in self.curve_items:
            plot.removeItem(item)
        self.curve_items = []
        for c in curves:
            colour = tuple(int(v * 255) for v in (FLAGGED_RGBA if c["flagged"] else TRUSTED_RGBA)[:3])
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

        self.export_button = QtWidgets.QPushButton("Export PLY…", toolTip="Write this pair's line points as a PLY file")
        self.open3d_button = QtWidgets.QPushButton("Open in Open3D",
                                                   toolTip="Open the cloud in Open3D's viewer (a separate window)")
        self.export_button.clicked.connect(self.export_ply_dialog)
        self.open3d_button.clicked.connect(self.open_in_open3d)
        self.info = QtWidgets.QLabel()
        self.info.setWordWrap(True)
        self.info.setSizePolicy(QtWidgets.QSizePolicy.Policy.Ignored, QtWidgets.QSizePolicy.Policy.Preferred)
        top = QtWidgets.QHBoxLayout()
        top.addWidget(self.export_button)
        top.addWidget(self.open3d_button)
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
        layout.addWidget(self.distances)
        layout.addWidget(self.colour_bar)
        self.curves: list[dict] = []
        document.currentPairChanged.connect(lambda _: self.refresh())
        document.resultChanged.connect(lambda pair_id: self.refresh() if pair_id == document.current_pair else None)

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
        if result is None:
            self.points, self.colours = np.zeros((0, 3)), np.zeros((0, 3))
            self.curves = []
            self.info.setText("No result for this pair yet: run the pipeline on it (F5).")
            self.colour_bar.set_scale(None)
        else:
            lo, hi = depth_range_m(result.lines)
            self.points, self.colours = line_points(result.lines, result.preprocessing, (lo, hi))
            self.curves = model_curves(result.lines)
            self._add_truth(pair_id, result)
            self.info.setText(f"{pair_id}: {len(result.lines)} energy line(s), {len(self.points)} points (Figure 101)."
                              " The white pyramid is the left camera, the grey one the right."
                              + " Drag to rotate, wheel to zoom." * isinstance(self.cloud, GLCloud))
            self.colour_bar.set_scale(colormap(np.linspace(lo, hi, 256), lo, hi, reverse=True), lo, hi,
                                      "depth (m), as in the Final lines view")
        self.distances.setText(distance_list(self.curves))
        self.export_button.setEnabled(len(self.points) > 0)
        self.open3d_button.setEnabled(len(self.points) > 0)
        if self.cloud is not None:
            self.cloud.set_cloud(self.points, self.colours, self._baseline_m(result), self.curves)

    def _add_truth(self, pair_id: str, result) -> None:
        """In generated projects (true depth known), each curve's error (:mod:`annotations.depth_errors`)."""
        from annotations.depth_errors import line_depth_errors, truth_depth

        try:
            truth = truth_depth(self.document.folder, pair_id) if self.document.folder else None
        except CatenaryError as exc:
            self.message.emit(f"No depth errors: {exc}")
            return
        if truth is None:
            return
        errors = {e.line_id: e for e in line_depth_errors(result.lines, *truth, result.preprocessing.Q)}
        for c in self.curves:
            if c["id"] in errors:
                c["truth"] = errors[c["id"]].describe()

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
        """The cloud and the fitted curves (:func:`pipeline.outputs.curve_points`), as the CLI writes them."""
        result = self.document.results.get(self.document.current_pair) if self.document.current_pair else None
        curve, curve_colours = curve_points(result.lines if result is not None else ())
        return write_point_cloud(path, np.concatenate([self.points, curve]),
                                 np.concatenate([self.colours, curve_colours]))

    def export_ply_dialog(self) -> None:
        if not len(self.points):
            show_error(self, "Nothing to export", "There are no detected lines in 3D on this pair yet.")
            return
        start = (self.document.folder / f"{self.document.current_pair}_lines.ply") if self.document.folder else Path.home()
        path, _ = QtWidgets.QFileDialog.getSaveFileName(self, "Export PLY", str(start), "PLY point cloud (*.ply)")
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
        process.start(sys.executable, ["-m", "gui.open3d_viewer", str(path)])
        self.message.emit("Opening Open3D's viewer…")

    def _viewer_done(self, process: QtCore.QProcess, code: int) -> None:
        if process not in self._processes:
            return
        self._processes.remove(process)
        if code != 0:
            output = bytes(process.readAll()).decode("utf-8", "replace").strip().splitlines()
            show_error(self, "Open3D's viewer could not start",
                       (output[-1] if output else "the viewer process failed") +
                       "\n\nThe PLY file can still be exported and opened in any point cloud viewer.")

    def shutdown(self) -> None:
        """End Open3D viewers still open (the app is closing): ask them to stop, then kill any that linger."""
        for process in list(self._processes):
            process.finished.disconnect()
            process.errorOccurred.disconnect()
            if process.state() != QtCore.QProcess.ProcessState.NotRunning:
                process.terminate()
                if not process.waitForFinished(2000):
                    process.kill()
                    process.waitForFinished(1000)
        self._processes.clear()


def distance_list(curves: list[dict]) -> str:
    """The lines' distances as rich text: trusted ones plain, flagged ones magenta with their reasons."""
    if not curves:
        return ""
    items = []
    for c in curves:
        truth = f" [{c['truth']}]" if c.get("truth") else ""
        if c["flagged"]:
            items.append(f"<span style='color:#ff40ff'>line {c['id']}: {c['label']}{truth} "
                         f"(depth unreliable: {'; '.join(c['flags'])})</span>")
        else:
            items.append(f"line {c['id']}: {c['label']}{truth}")
    return "Nearest distance, 95 % interval: " + " &nbsp;·&nbsp; ".join(items)
