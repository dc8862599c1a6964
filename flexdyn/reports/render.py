"""Pictures of the motion: a run's panels, deformed, in the inertial frame (pyvista, headless).

A point X of a panel (panel axes) is drawn at

    x = r_O(t) + R(t) (X + S u(X, t)),

with r_O, R the panel's origin and panel-to-ground rotation from :func:`motion.panel_motion`,
u the run's field ``fields_PANEL.xdmf`` (full-order runs, reduced runs with ``--fields``;
for other reduced runs it is rebuilt first from their ``modal_PANEL.npz``, u = Phi q, in a
separate process: :func:`fields.reconstruct_fields`) and S the display scale. Colour is |u| in metres (unscaled); every frame's axes are drawn
as arrows. Off-screen rendering needs no display: EGL when VTK can use it, else a private
Xvfb.
"""

from __future__ import annotations

import atexit
import json
import os
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flexdyn.errors import InputError
from flexdyn.models.fields import field_path, modal_path, stale_fields
from flexdyn.kinematics.carrier import replayed_scene
from flexdyn.kinematics.motion import frame_motion, panel_motion
from flexdyn.input.scene import Scene, load_scene

SCALE_FRACTION = 0.1          # default: peak displacement drawn as 10 % of the largest panel
GIF_FRAMES = 40
AXIS_COLOURS = ("#d62728", "#2ca02c", "#1f77b4")
BACKGROUND = "white"
SCALARS = "displacement (m)"  # |u|, unscaled


@dataclass
class PanelField:
    """A panel's displacement history read from XDMF (panel axes, m)."""

    panel: str
    points: np.ndarray      # (np, 3) reference positions X
    cells: dict             # pyvista cell type -> connectivity (nc, nodes)
    t: np.ndarray           # (nt,)
    u: np.ndarray           # (nt, np, 3)


@dataclass
class RunFields:
    """A run directory's scene and panel fields."""

    directory: Path
    scene: Scene
    fields: dict[str, PanelField]

    @property
    def times(self) -> np.ndarray:
        """Output times common to every panel (the shortest panel history)."""
        return min((f.t for f in self.fields.values()), key=len)

    def peak(self, indices=None) -> float:
        """Largest |u| over all panels, at the output indices given (default: all)."""
        peaks = []
        for f in self.fields.values():
            u = f.u if indices is None else f.u[np.minimum(indices, len(f.t) - 1)]
            peaks.append(float(np.linalg.norm(u, axis=2).max()) if u.size else 0.0)
        return max(peaks)

    def size(self) -> float:
        """Largest panel dimension."""
        return max(max(p.length, p.width, p.thickness) for p in self.scene.panels.values())


_VTK_CELLS = {"hexahedron": "HEXAHEDRON", "hexahedron27": "TRIQUADRATIC_HEXAHEDRON",
              "hexahedron20": "QUADRATIC_HEXAHEDRON", "tetra": "TETRA",
              "tetra10": "QUADRATIC_TETRA"}


def read_field(path: Path, panel: str) -> PanelField:
    """Read ``fields_PANEL.xdmf`` (and continuation files ``fields_PANEL.from-*.xdmf`` of a
    resumed full-order run, later times taking precedence)."""
    import meshio
    import pyvista as pv

    paths = [path] + sorted(path.parent.glob(f"fields_{panel}.from-*.xdmf"),
                            key=lambda p: float(p.name.split(".from-")[1][:-len("s.xdmf")]))
    times, values, points, cells = [], [], None, None
    for p in paths:
        try:
            with meshio.xdmf.TimeSeriesReader(str(p)) as reader:
                pts, blocks = reader.read_points_cells()
                steps = [reader.read_data(k) for k in range(reader.num_steps)]
        except Exception as exc:  # noqa: BLE001  (h5py/XML errors of a damaged file)
            raise InputError(str(p), f"cannot read the field file ({exc})") from None
        if points is None:
            points = pts
            cells = {getattr(pv.CellType, _VTK_CELLS[b.type]): b.data for b in blocks
                     if b.type in _VTK_CELLS}
        t_new = np.array([s[0] for s in steps], dtype=float)
        if times:  # a continuation replaces what the previous file had from its start on
            keep = times[-1] < (t_new[0] if len(t_new) else np.inf) - 1e-12
            times[-1], values[-1] = times[-1][keep], values[-1][keep]
        times.append(t_new)
        values.append(np.array([s[1]["u"] for s in steps]).reshape(len(steps), -1, 3))
    return PanelField(panel, points, cells, np.concatenate(times), np.concatenate(values))


def load_run(directory: Path, scene_file: Path | None = None,
             fields_dir: Path | None = None) -> RunFields:
    """The scene (from ``summary.json``'s ``scene_path`` or ``scene_file``) and every
    panel's field of a run directory (the field files in ``fields_dir`` if given)."""
    directory = Path(directory)
    summary_path = directory / "summary.json"
    if not summary_path.is_file():
        raise InputError(str(directory), "not a run directory (no summary.json)")
    summary = json.loads(summary_path.read_text())
    if scene_file is None:
        if "scene_path" not in summary:
            raise InputError(f"{summary_path}: scene_path",
                             "the run does not record its scene file: give --scene FILE")
        scene_file = Path(summary["scene_path"])
    scene = replayed_scene(load_scene(scene_file), directory)   # the motion actually run
    fields = {}
    for name in scene.panels:
        path = field_path(fields_dir or directory, name)
        if not path.is_file():
            raise InputError(str(directory), f"no {path.name} and no {modal_path('', name)}: "
                             "rerun it (flexdyn run SCENE --model "
                             f"{summary.get('model', 'kg')} --fields)")
        fields[name] = read_field(path, name)
    return RunFields(directory, scene, fields)


def default_scale(run: RunFields, indices=None) -> float:
    """S such that the peak displacement at the output indices shown (default: all) is
    drawn as 10 % of the largest panel (a run stopped as unstable does not blow the scale
    up for the times before)."""
    peak = run.peak(indices)
    return SCALE_FRACTION * run.size() / peak if peak > 0 else 1.0


def rigid_motion(scene: Scene, t_out: np.ndarray) -> tuple[dict, dict]:
    """Panel and frame placements (rotation (nt, 3, 3), position (nt, 3)) at times t_out.

    Root frames given by body rates have their attitude integrated along the time grid
    (``motion``), so it is evaluated on a fine grid from 0 and sampled at ``t_out``."""
    t_out = np.asarray(t_out, dtype=float)
    grid = np.union1d(t_out, np.linspace(0.0, max(float(t_out.max()), 0.0), 4001))
    index = np.searchsorted(grid, t_out)
    panels = {}
    for name, panel in scene.panels.items():
        m = panel_motion(scene, panel, grid)
        panels[name] = (m.rotation[index], m.position[index])
    frames = {}
    for name in scene.frames:
        m = frame_motion(scene, name, grid)
        frames[name] = (m.rotation[index], m.position[index])
    return panels, frames


def _nearest(times: np.ndarray, t: float) -> int:
    step = float(np.median(np.diff(times))) if len(times) > 1 else 0.0
    if t < times[0] - step or t > times[-1] + step:
        raise InputError("--time", f"{t:g} s is outside the run's output times "
                         f"{times[0]:g}..{times[-1]:g} s")
    return int(np.argmin(np.abs(times - t)))


def start_offscreen() -> None:
    """Make VTK render without a display: EGL if it works here, else a private Xvfb."""
    import pyvista as pv

    pv.OFF_SCREEN = True
    if os.environ.get("DISPLAY") or os.environ.get("VTK_DEFAULT_OPENGL_WINDOW"):
        return
    if _probe({**os.environ, "VTK_DEFAULT_OPENGL_WINDOW": "vtkEGLRenderWindow"}):
        os.environ["VTK_DEFAULT_OPENGL_WINDOW"] = "vtkEGLRenderWindow"
        return
    _start_xvfb()


_PROBE = ("import pyvista as pv; p = pv.Plotter(off_screen=True, window_size=(8, 8)); "
          "p.add_mesh(pv.Sphere()); assert p.screenshot().shape == (8, 8, 3)")


def _probe(env: dict) -> bool:
    try:
        result = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True,
                                timeout=120)
    except (OSError, subprocess.TimeoutExpired):
        return False
    return result.returncode == 0


def _start_xvfb() -> None:
    """Start Xvfb on a free display (it picks the number) and stop it at exit."""
    xvfb = shutil.which("Xvfb")
    if xvfb is None:
        raise InputError("render", "no display, VTK cannot use EGL here and Xvfb is not "
                         "installed (Debian package xvfb)")
    read, write = os.pipe()
    proc = subprocess.Popen([xvfb, "-displayfd", str(write), "-screen", "0", "1920x1080x24",
                             "-nolisten", "tcp"], pass_fds=(write,),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    os.close(write)
    with os.fdopen(read) as fh:
        number = fh.readline().strip()
    if not number:
        proc.kill()
        raise InputError("render", "Xvfb did not start (no display number)")
    atexit.register(proc.terminate)
    os.environ["DISPLAY"] = f":{number}"


class Picture:
    """One off-screen plotter showing a run at chosen output indices (fixed camera)."""

    def __init__(self, run: RunFields, scale: float, size: tuple[int, int], indices):
        import pyvista as pv

        start_offscreen()
        self.pv, self.run, self.scale = pv, run, scale
        self.times = run.times
        self.indices = list(indices)
        self.panels, self.frames = rigid_motion(run.scene, self.times[self.indices])
        self.clim = (0.0, max(run.peak(self.indices), 1e-300))
        self.arrow = 0.2 * run.size()
        self.size = size
        self.plotter = pv.Plotter(off_screen=True, window_size=list(size))
        self.plotter.set_background(BACKGROUND)
        self._camera()

    def surfaces(self, j: int) -> dict:
        """The panels' deformed surfaces at the j-th chosen index, in ground coordinates."""
        pv, k = self.pv, self.indices[j]
        out = {}
        for name, f in self.run.fields.items():
            R, r = self.panels[name][0][j], self.panels[name][1][j]
            kk = min(k, len(f.t) - 1)
            u = f.u[kk]
            grid = pv.UnstructuredGrid(f.cells, (f.points + self.scale * u) @ R.T + r)
            grid.point_data[SCALARS] = np.linalg.norm(u, axis=1)
            out[name] = grid.extract_surface(nonlinear_subdivision=2,
                                             algorithm="dataset_surface")
        return out

    def _camera(self) -> None:
        """Fit the camera once to everything the chosen times will show."""
        lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
        for j in range(len(self.indices)):
            for s in self.surfaces(j).values():
                b = np.array(s.bounds).reshape(3, 2)
                lo, hi = np.minimum(lo, b[:, 0]), np.maximum(hi, b[:, 1])
            for R, r in self.frames.values():
                lo, hi = np.minimum(lo, r[j] - self.arrow), np.maximum(hi, r[j] + self.arrow)
        box = self.pv.Box(bounds=np.column_stack([lo, hi]).ravel())
        self.plotter.add_mesh(box, opacity=0.0, name="bounds")
        self.plotter.view_isometric()
        self.plotter.reset_camera()
        self.plotter.camera.zoom(1.1)

    def draw(self, j: int) -> np.ndarray:
        """Draw the j-th chosen time and return the image (H, W, 3)."""
        p, pv = self.plotter, self.pv
        for name, surface in self.surfaces(j).items():
            p.add_mesh(surface, scalars=SCALARS, cmap="viridis", clim=self.clim,
                       smooth_shading=True, name=f"panel-{name}", reset_camera=False,
                       scalar_bar_args={"title": SCALARS, "color": "black", "fmt": "%.2g",
                                        "vertical": False, "position_x": 0.25, "n_labels": 3,
                                        "position_y": 0.03, "width": 0.5, "height": 0.08})
        for name, (R, r) in self.frames.items():
            for a in range(3):
                arrow = pv.Arrow(start=r[j], direction=R[j][:, a], scale=self.arrow,
                                 tip_length=0.25, tip_radius=0.08, shaft_radius=0.025)
                p.add_mesh(arrow, color=AXIS_COLOURS[a], name=f"axis-{name}-{a}",
                           reset_camera=False)
        t = self.times[self.indices[j]]
        p.add_text(f"{self.run.scene.name}   t = {t:.3f} s   displacement x {self.scale:.3g}",
                   position=(10, self.size[1] - 28), font_size=10, color="black", name="label")
        return p.screenshot(return_img=True)

    def close(self) -> None:
        self.plotter.close()


def render(directory: Path, out: Path, t: float | None = None, scale: float | None = None,
           size: tuple[int, int] = (1024, 768), frames: int = GIF_FRAMES,
           scene_file: Path | None = None) -> Path:
    """Render a run directory to ``out``: a PNG at time t (default: the last output time)
    or, for ``.gif``, an animation over the run (``frames`` evenly spaced output times)."""
    out = Path(out)
    kind = out.suffix.lower()
    if kind not in (".png", ".gif"):
        raise InputError("--out", f"expected a .png or .gif file, not {out.name!r}")
    if "dolfinx" in sys.modules:  # VTK next to DOLFINx aborts (see flexdyn.models.fields)
        return _render_in_subprocess(directory, out, t, scale, size, frames, scene_file)
    run = load_run(directory, scene_file, rebuild_fields(Path(directory), scene_file))
    times = run.times
    if len(times) == 0:
        raise InputError(str(directory), "the field files hold no time steps")
    if kind == ".png":
        indices = [_nearest(times, times[-1] if t is None else t)]
    else:
        indices = np.unique(np.linspace(0, len(times) - 1, min(frames, len(times))).round()
                            .astype(int))
    scale = default_scale(run, indices) if scale is None else scale
    picture = Picture(run, scale, size, indices)
    try:
        images = [picture.draw(j) for j in range(len(indices))]
    finally:
        picture.close()
    out.parent.mkdir(parents=True, exist_ok=True)
    from PIL import Image

    if kind == ".png":
        Image.fromarray(images[0]).save(out, optimize=True)
    else:
        gif = [Image.fromarray(im).convert("P", palette=Image.ADAPTIVE, colors=128)
               for im in images]
        gif[0].save(out, save_all=True, append_images=gif[1:], duration=80, loop=0,
                    optimize=True)
    return out


def _package_env() -> dict:
    """The environment of a child ``python -m flexdyn...`` that imports this package."""
    return {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(Path(__file__).resolve().parents[2]), os.environ.get("PYTHONPATH", "")])}


def rebuild_fields(directory: Path, scene_file: Path | None = None) -> Path:
    """Where the run's field files are: the run directory, after rebuilding from the modal
    coordinates those of a reduced run that are missing or stale (a DOLFINx process of its
    own); a temporary directory if the run's cannot be written."""
    if not stale_fields(directory):
        return directory
    target = directory
    if not os.access(directory, os.W_OK):
        import tempfile

        target = Path(tempfile.mkdtemp(prefix="flexdyn-fields-"))
        atexit.register(shutil.rmtree, target, True)
    cmd = [sys.executable, "-m", "flexdyn.models.fields", str(directory), str(target)]
    cmd += [str(scene_file)] if scene_file is not None else []
    result = subprocess.run(cmd, env=_package_env(), capture_output=True, text=True)
    if result.returncode != 0:
        lines = (result.stderr.strip() or f"exit status {result.returncode}").splitlines()
        raise InputError(str(directory), "cannot rebuild the fields from the modal "
                         f"coordinates: {lines[-1].removeprefix('flexdyn: error: ')}")
    for line in result.stderr.splitlines():
        print(line, file=sys.stderr)
    return target


def _render_in_subprocess(directory, out, t, scale, size, frames, scene_file) -> Path:
    """:func:`render` through ``flexdyn render`` in a fresh interpreter without DOLFINx."""
    cmd = [sys.executable, "-m", "flexdyn.cli", "--quiet", "render", str(directory),
           "--out", str(out), "--size", f"{size[0]}x{size[1]}", "--frames", str(frames)]
    cmd += ["--time", repr(float(t))] if t is not None else []
    cmd += ["--scale", repr(float(scale))] if scale is not None else []
    cmd += ["--scene", str(scene_file)] if scene_file is not None else []
    result = subprocess.run(cmd, env=_package_env(), capture_output=True, text=True)
    if result.returncode != 0:
        lines = (result.stderr.strip() or f"exit status {result.returncode}").splitlines()
        raise InputError("render", lines[-1].removeprefix("flexdyn: error: "))
    return out
