"""Open3D's viewer on a PLY point cloud, run as its own process by the 3D pane.

``python -m gui.qt.open3d_viewer CLOUD.ply``: shows the cloud with the left
camera's axes at the origin (red x right, green y down, blue z forward).
Exits 2 with a one-line message when the file is missing or no window can be opened.
"""

from __future__ import annotations

import sys


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if len(argv) != 1:
        print("usage: python -m gui.qt.open3d_viewer CLOUD.ply", file=sys.stderr)
        return 2
    from pipeline.errors import CatenaryError
    from pipeline.outputs import read_point_cloud

    try:
        points, colours = read_point_cloud(argv[0])
    except CatenaryError as exc:
        print(f"open3d viewer: {exc}", file=sys.stderr)
        return 2
    import numpy as np
    import open3d as o3d

    cloud = o3d.geometry.PointCloud()
    cloud.points = o3d.utility.Vector3dVector(np.asarray(points, np.float64))
    cloud.colors = o3d.utility.Vector3dVector(np.asarray(colours, np.float64))
    extent = float(np.max(np.ptp(points, axis=0))) if len(points) > 1 else 1.0
    camera = o3d.geometry.TriangleMesh.create_coordinate_frame(size=max(extent * 0.05, 0.05))
    try:
        o3d.visualization.draw_geometries([cloud, camera], window_name=f"Catenary: {argv[0]}")
    except RuntimeError as exc:
        print(f"open3d viewer: cannot open a window ({exc})", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
