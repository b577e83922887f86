"""Meshcat visualisation of a re-orientation run, live and as a self-contained HTML replay.

`start_meshcat(host, port)` opens a Meshcat server bound to `host` (localhost by default: Drake's own
default listens on every interface). `Recorder` adds to a re-orientation diagram (through its
`hook`, a `diagram_hook` of `build_reorientation_diagram`) a `MeshcatVisualizer` for the arm and a
`SceneDecorations` system that draws, under "/tanview":

* the camera: a frustum from its pose and intrinsics, its optical ray (dashed), a small body,
  moved with the camera when a bump knocks it (issue 14, fault 2: `sim.station.camera_at`);
* the rim point p (a sphere) and its tangent plane T_p(S) (a translucent 0.12 m square) moving with
  the object, and the viewing direction from the camera centre to p. p and its normal come from
  the ground truth (`ground_truth.rim_point_for_pixel` at the start pose with the supervisor's
  contour point once Step 3 has measured it, the top of the head before that): display only, no
  port of this system is connected to anything;
* the phase: Meshcat has no text objects, so each phase has a textured label ("phase: servo --
  Steps 4-7 ...") and its own colour of the T_p(S) patch, and only the current phase's label and
  patch are visible (visibility is animatable, so the replay shows the phases too; colour is not);
  a legend board lists all phases with their colours;
* a dashboard beside the scene: the camera image with the tracked lights (green crosses) and the
  contour point and tangent (yellow), as a texture (a textured quad, an in-memory OBJ + MTL + PNG
  mesh) refreshed at about 2 Hz, and a plot of the control vector (log |s1|, |s2| for the signed
  residual, log C1, C2 for the paper's) over time, as 3-D poly-lines on a board, phases shaded,
  redrawn at about 2 Hz.

Replay: SetObject is not animatable in Meshcat, so while recording each camera frame shown is a
separate textured quad made visible for its interval, and the plot is drawn complete at the end
with an animated cover that uncovers it in step with the replay's clock.

Cost: everything runs in one periodic publish event at the camera's frame rate; the work is spread
over the ticks so that no tick costs more than a few ms (`SceneDecorations.stats()` reports it).
The camera frame is read in that publish event at the tracker's own frame times (a publish at t
comes before the updates at t), so it is the frame the tracker reads next. On ticks where the
plant also steps the tracker renders it again (measured: the cache does not survive the step),
so the dashboard costs one extra render per image refresh (every 0.5 s live, 1 s recorded).
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

import cv2
import numpy as np
from pydrake.common import MemoryFile
from pydrake.common.value import AbstractValue
from pydrake.geometry import (
    Box,
    Cylinder,
    InMemoryMesh,
    Mesh,
    Meshcat,
    MeshcatParams,
    MeshcatVisualizer,
    MeshcatVisualizerParams,
    Rgba,
    Sphere,
)
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import EventStatus, LeafSystem
from pydrake.systems.sensors import ImageRgba8U

from ..evaluation import ground_truth
from ..sim.station import camera_at
from ..systems.phases import Phase
from .plots import COMPONENT_COLORS, phase_color, phase_label

if TYPE_CHECKING:
    from collections.abc import Sequence

    from pydrake.systems.framework import Context, DiagramBuilder

    from ..sim.diagram import ReorientationDiagram
    from ..sim.scenario import Scenario
    from ..sim.station import CameraModel

ROOT = "/tanview"


def start_meshcat(host: str = "localhost", port: int | None = None) -> Meshcat:
    """A Meshcat server listening on `host` (default localhost only; "*" means every interface)
    and `port` (None: Drake's search from 7000 up). Prints nothing; see `Meshcat.web_url()`."""
    return Meshcat(MeshcatParams(host=host, port=port))


# ---------------------------------------------------------------------------------------------
# Small drawing helpers
def _rgba(rgb: Sequence[float], a: float = 1.0) -> Rgba:
    return Rgba(float(rgb[0]), float(rgb[1]), float(rgb[2]), float(a))


def _pale(rgb: Sequence[float], k: float = 0.22):
    """`rgb` blended with white (opaque stand-in for a translucent band)."""
    return tuple(1.0 - k * (1.0 - float(c)) for c in rgb)


def _png(img_rgb: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".png", cv2.cvtColor(img_rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_PNG_COMPRESSION, 3])
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return buf.tobytes()


_quad_counter = [0]


def _jpg(img_rgb: np.ndarray, quality: int = 88) -> bytes:
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(img_rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise RuntimeError("JPEG encoding failed")
    return buf.tobytes()


def textured_quad(image: bytes, width: float, height: float, ext: str = ".png") -> Mesh:
    """A `width` x `height` rectangle in its local x-z plane, facing -y, showing the encoded image
    (`ext` ".png" or ".jpg"; self-lit: an emissive map, so the scene's lights do not shade it)."""
    _quad_counter[0] += 1
    name = f"tex{_quad_counter[0]}"
    w, h = width / 2.0, height / 2.0
    obj = (
        f"mtllib {name}.mtl\n"
        f"v {-w} 0 {-h}\nv {w} 0 {-h}\nv {w} 0 {h}\nv {-w} 0 {h}\n"
        "vt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nvn 0 -1 0\n"
        f"usemtl {name}\nf 1/1/1 2/2/1 3/3/1 4/4/1\n"
    )
    mtl = f"newmtl {name}\nKa 0 0 0\nKd 0 0 0\nKs 0 0 0\nKe 1 1 1\nmap_Ke {name}{ext}\n"
    return Mesh(
        InMemoryMesh(
            mesh_file=MemoryFile(obj, ".obj", f"{name}.obj"),
            supporting_files={
                f"{name}.mtl": MemoryFile(mtl, ".mtl", f"{name}.mtl"),
                f"{name}{ext}": MemoryFile(image, ext, f"{name}{ext}"),
            },
        )
    )


_flat_png_cache = {}


def flat_quad(rgb: Sequence[float], width: float, height: float) -> Mesh:
    """A self-lit rectangle of one colour (same look as the textures beside it)."""
    key = tuple(int(round(255 * float(c))) for c in rgb[:3])
    if key not in _flat_png_cache:
        _flat_png_cache[key] = _png(np.full((4, 4, 3), key, np.uint8))
    return textured_quad(_flat_png_cache[key], width, height)


def text_image(
    lines: Sequence[str | tuple],
    width_px: int,
    height_px: int,
    bg: Sequence[float] = (1.0, 1.0, 1.0),
    fg: Sequence[float] = (0.1, 0.1, 0.1),
    scale: float = 1.0,
    thickness: int = 2,
    align: str = "left",
    swatch_px: int = 0,
) -> np.ndarray:
    """An RGB image holding `lines` of text, each a str or (str, swatch_rgb, text_rgb)."""
    img = np.zeros((height_px, width_px, 3), np.uint8)
    img[:] = [int(255 * c) for c in bg]
    n = max(1, len(lines))
    step = height_px / n
    font = cv2.FONT_HERSHEY_DUPLEX
    for i, line in enumerate(lines):
        text, swatch, col = (line, None, fg) if isinstance(line, str) else (list(line) + [fg])[:3]
        (tw, th), base = cv2.getTextSize(text, font, scale, thickness)
        y = int((i + 0.5) * step + th / 2)
        x = 8
        if swatch is not None and swatch_px:
            s = swatch_px
            cv2.rectangle(
                img, (x, int(y - th / 2 - s / 2)), (x + s, int(y - th / 2 + s / 2)), [int(255 * c) for c in swatch], -1
            )
            x += s + 10
        if align == "center":
            x = max(2, (width_px - tw) // 2)
        elif align == "right":
            x = max(2, width_px - tw - 8)
        cv2.putText(img, text, (x, y), font, scale, [int(255 * c) for c in col], thickness, cv2.LINE_AA)
    return img


def text_runs(
    runs: Sequence[tuple[str, Sequence[float]]],
    width_px: int,
    height_px: int,
    bg: Sequence[float] = (1.0, 1.0, 1.0),
    scale: float = 0.75,
    thickness: int = 1,
) -> np.ndarray:
    """An RGB image holding one line of text made of (text, rgb) runs, each in its own colour."""
    img = np.zeros((height_px, width_px, 3), np.uint8)
    img[:] = [int(255 * c) for c in bg]
    font = cv2.FONT_HERSHEY_DUPLEX
    x = 8
    for text, col in runs:
        (tw, th), _ = cv2.getTextSize(text, font, scale, thickness)
        cv2.putText(
            img, text, (x, (height_px + th) // 2), font, scale, [int(255 * c) for c in col], thickness, cv2.LINE_AA
        )
        x += tw
    return img


def _segments(points: np.ndarray):
    """(start, end) 3xN arrays joining consecutive finite points of a 3xM poly-line."""
    ok = np.all(np.isfinite(points), axis=0)
    pair = ok[:-1] & ok[1:]
    return points[:, :-1][:, pair], points[:, 1:][:, pair]


def _nice_extent(t: float) -> float:
    """Plot time extent: at least 20 s, rounded up to 10 s, with room to grow."""
    return float(max(20.0, 10.0 * np.ceil((t + 2.0) / 10.0)))


class Layout:
    """Where things go (world frame, metres). The dashboard is a board in its own frame D
    (x right, z up, facing -y towards the default view)."""

    X_WD = RigidTransform([-1.35, 0.9, 1.72])
    view_camera = np.array([-1.3, -5.6, 2.6])
    view_target = np.array([-1.3, 0.3, 1.6])
    view_fov_deg = 42.0
    frustum_depth = 3.25  # m, far rectangle of the drawn frustum
    image_size_m = (1.16, 0.87)  # image panel (4:3)
    image_centre_D = (-1.45, 0.0, 0.55)
    image_px = (320, 240)  # texture resolution of the camera image
    plot_rect_D = (-0.55, 0.20, 2.15, 0.78)  # data area x0, z0, width, height
    board_margin = (0.22, 0.16, 0.06, 0.16)  # left, bottom, right, top around the data area
    legend_centre_D = (2.12, 0.0, 0.59)
    legend_size_m = (0.8, 0.98)
    label_centre_D = (0.52, 0.0, 1.25)
    label_size_m = (2.9, 0.17)


# ---------------------------------------------------------------------------------------------
class SceneDecorations(LeafSystem):
    """Draws the camera, p, T_p(S), the viewing direction, the phase, the camera image and the
    control-vector plot in Meshcat (see the module docstring). Display only: no output ports.

    Inputs: `plant_state` (12), `phase` (1: the run's Phase code), `tangent_fit` (abstract dict:
    Step 3's measurement), `c_functions` (2),
    `signed_residuals` (2), `light_uv` (2n), `light_valid` (n), `color_image` (ImageRgba8U).
    One periodic publish event at `period` (the camera's frame period): the scene is updated every
    `scene_every` ticks (about 10 Hz), the camera image every `image_period` s and the plot every
    `plot_period` s. `record`: also write the animated replay (see `finalize`)."""

    def __init__(
        self,
        meshcat: Meshcat,
        camera: CameraModel,
        n_lights: int,
        period: float = 1.0 / 30.0,
        scenario: Scenario | None = None,
        q_home: np.ndarray | None = None,
        residual: str = "signed",
        tolerance: float = 2e-3,
        record: bool = False,
        image_period: float | None = None,
        plot_period: float = 0.5,
        scene_every: int = 3,
        show_image: bool = True,
        layout: Layout | None = None,
    ):
        super().__init__()
        self.meshcat = meshcat
        self.camera = camera
        self.scenario = scenario
        self.q_home = None if q_home is None else np.asarray(q_home, float)
        self.residual = residual
        self.tolerance = float(tolerance)
        self.record = bool(record)
        self.period = float(period)
        self.n = int(n_lights)
        self.L = layout or Layout()
        self.show_image = bool(show_image)
        if image_period is None:
            image_period = 1.0 if record else 0.5
        self._image_every = max(1, int(round(image_period / self.period)))
        self._plot_every = max(1, int(round(plot_period / self.period)))
        self._scene_every = max(1, int(scene_every))
        # Spread the work: scene ticks k = 0 (mod scene_every); a grabbed frame is drawn on the tick
        # after the grab, k = 1 (mod image_every); the plot goes on the ticks that clash least.
        lcm = int(np.lcm.reduce([self._plot_every, self._scene_every, self._image_every]))
        self._plot_offset = min(
            range(self._plot_every),
            key=lambda o: sum(
                1
                for k in range(o, lcm, self._plot_every)
                if k % self._scene_every == 0 or k % self._image_every == 1 % self._image_every
            ),
        )
        self._q = self.DeclareVectorInputPort("plant_state", 12)
        self._phase_in = self.DeclareVectorInputPort("phase", 1)
        self._fit = self.DeclareAbstractInputPort("tangent_fit", AbstractValue.Make({}))
        self._C = self.DeclareVectorInputPort("c_functions", 2)
        self._s = self.DeclareVectorInputPort("signed_residuals", 2)
        self._uv = self.DeclareVectorInputPort("light_uv", 2 * self.n)
        self._valid = self.DeclareVectorInputPort("light_valid", self.n)
        self._image = self.DeclareAbstractInputPort("color_image", AbstractValue.Make(ImageRgba8U()))
        self.DeclareInitializationPublishEvent(self._on_init)
        self.DeclarePeriodicPublishEvent(self.period, 0.0, self._on_tick)
        # y range of the plot in log10 units.
        self.y_range = (-4.0, 0.5) if residual == "signed" else (-8.0, 1.0)
        self._reset()

    # -- bookkeeping (display only: Python-side, never read by the control diagram) -------------
    def _reset(self):
        self._samples = []  # (t, y1, y2)
        self._phase = None
        self._phase_log_len = 0
        self._phase_log = []
        self._sp = None  # SurfacePoint of p
        self._sp_from_fit = False
        self._extent = None
        self._frames = []  # recorded image frames: (path, t)
        self._t_last = 0.0
        self._ticks = 0
        self._cost = {"tick": [], "scene": [], "image": [], "plot": [], "render_wait": []}
        self._finalized = False
        self._grabbed = None  # (t, downscaled rgb, full width) of the frame to draw next
        self._t_grab = None  # time of the last grab (the initialisation tick repeats t = 0)
        self._camera_moved = None  # whether the camera is drawn moved by a bump (issue 14, fault 2)

    def stats(self) -> dict:
        """Mean and max cost (ms) of each kind of work, and how often each ran: "tick" is a whole
        publish event, "render_wait" the frame grab (reading the camera image)."""
        out = {}
        for k, v in self._cost.items():
            if v:
                a = 1e3 * np.asarray(v)
                out[k] = {
                    "n": len(v),
                    "mean_ms": float(a.mean()),
                    "max_ms": float(a.max()),
                    "total_s": float(a.sum() / 1e3),
                }
        out["ticks"] = self._ticks
        out["sim_time_s"] = self._t_last
        return out

    def _rec_t(self, t: float):
        return t if self.record else None

    # -- static scene ---------------------------------------------------------------------------
    def _on_init(self, context: Context, event: object | None = None):
        self._reset()
        m = self.meshcat
        m.Delete(ROOT)
        self._draw_camera()
        self._draw_dashboard_static()
        self._draw_object_marks()
        m.SetProperty("/Cameras/default/rotated/<object>", "fov", float(self.L.view_fov_deg))
        m.SetCameraPose(self.L.view_camera, self.L.view_target)
        self._on_tick(context)
        return EventStatus.Succeeded()

    def _draw_camera(self):
        m, cam, L = self.meshcat, self.camera, self.L
        X = cam.X_WC
        c = X.translation()
        us = np.array([-0.5, cam.width - 0.5])
        vs = np.array([-0.5, cam.height - 0.5])

        def corners(depth: float):
            pts = [
                [(u + 0.5 - cam.cx) / cam.fx * depth, (v + 0.5 - cam.cy) / cam.fy * depth, depth]
                for u, v in ((us[0], vs[0]), (us[1], vs[0]), (us[1], vs[1]), (us[0], vs[1]))
            ]
            return X.multiply(np.array(pts).T)

        far, near = corners(L.frustum_depth), corners(0.35)
        start = np.column_stack([np.tile(c[:, None], (1, 4)), far, near])
        end = np.column_stack([far, np.roll(far, -1, axis=1), np.roll(near, -1, axis=1)])
        m.SetLineSegments(f"{ROOT}/camera/frustum", start, end, 1.5, Rgba(0.15, 0.15, 0.2, 0.8))
        # Optical ray, dashed.
        zC = X.rotation().matrix()[:, 2]
        d = np.linspace(0.0, L.frustum_depth + 0.3, 60)
        pts = c[:, None] + zC[:, None] * d[None, :]
        m.SetLineSegments(f"{ROOT}/camera/optical_ray", pts[:, 0::2], pts[:, 1::2], 1.5, Rgba(0.2, 0.2, 0.9, 0.9))
        # Body: a box behind the centre and a lens.
        m.SetObject(f"{ROOT}/camera/body", Box(0.10, 0.08, 0.14), Rgba(0.2, 0.2, 0.25, 1.0))
        m.SetTransform(f"{ROOT}/camera/body", X.multiply(RigidTransform([0, 0, -0.08])))
        m.SetObject(f"{ROOT}/camera/lens", Cylinder(0.03, 0.04), Rgba(0.05, 0.05, 0.05, 1.0))
        m.SetTransform(f"{ROOT}/camera/lens", X.multiply(RigidTransform([0, 0, -0.005])))
        # Viewing direction (camera centre -> p): a unit cylinder along z, scaled in a child path
        # (SetTransform would reset a scale set on the same path).
        m.SetObject(f"{ROOT}/view_ray/scaled/rod", Cylinder(0.004, 1.0), Rgba(1.0, 0.55, 0.0, 0.9))
        m.SetTransform(f"{ROOT}/view_ray/scaled/rod", RigidTransform([0, 0, 0.5]))

    def _draw_object_marks(self):
        m = self.meshcat
        base = f"{ROOT}/object/p"
        m.SetObject(f"{base}/dot", Sphere(0.008), Rgba(1.0, 0.85, 0.1, 1.0))
        m.SetObject(f"{base}/normal/rod", Cylinder(0.0015, 0.06), Rgba(0.9, 0.9, 0.1, 1.0))
        m.SetTransform(f"{base}/normal/rod", RigidTransform([0, 0, 0.03]))
        for name in (p.key for p in Phase):
            m.SetObject(f"{base}/patch/{name}", Box(0.12, 0.12, 0.0012), _rgba(phase_color(name), 0.45))
            m.SetProperty(f"{base}/patch/{name}", "visible", False, self._rec_t(0.0))
        if self.scenario is None:
            m.SetProperty(f"{ROOT}/object", "visible", False, self._rec_t(0.0))
            m.SetProperty(f"{ROOT}/view_ray", "visible", False, self._rec_t(0.0))

    def _D(self, p: np.ndarray):
        return f"{ROOT}/dashboard/{p}"

    def _draw_dashboard_static(self):
        m, L = self.meshcat, self.L
        m.SetTransform(f"{ROOT}/dashboard", L.X_WD)
        # Image panel frame.
        w, h = L.image_size_m
        cx, _, cz = L.image_centre_D
        m.SetObject(self._D("image/frame"), flat_quad((0.15, 0.15, 0.15), w + 0.04, h + 0.04))
        m.SetTransform(self._D("image/frame"), RigidTransform([cx, 0.012, cz]))
        title = text_image(
            ["camera image: tracked lights (green),", "contour point and its tangent (yellow)"],
            600,
            100,
            bg=(0.97, 0.97, 0.97),
            scale=0.75,
            thickness=1,
            align="center",
        )
        m.SetObject(self._D("image/title"), textured_quad(_png(title), w + 0.04, (w + 0.04) * 100 / 600))
        m.SetTransform(self._D("image/title"), RigidTransform([cx, 0.0, cz + h / 2 + 0.02 + (w + 0.04) * 50 / 600]))
        # Plot board and fixed labels.
        x0, z0, pw, ph = L.plot_rect_D
        ml, mb, mr, mt = L.board_margin
        bw, bh = pw + ml + mr, ph + mb + mt
        m.SetObject(self._D("plot/board"), flat_quad((1.0, 1.0, 1.0), bw, bh))
        m.SetTransform(self._D("plot/board"), RigidTransform([x0 - ml + bw / 2, 0.02, z0 - mb + bh / 2]))
        lo, hi = self.y_range
        decades = np.arange(np.ceil(lo), np.floor(hi) + 1)
        self._zdec = z0 + ph * (decades - lo) / (hi - lo)
        # y tick labels: one texture in the left margin, rows at the decade lines.
        px_per_m = 500
        lab_h = int(round(ph * px_per_m))
        lab_w = int(round((ml - 0.02) * px_per_m))
        img = np.full((lab_h, lab_w, 3), 255, np.uint8)
        for dec, z in zip(decades, self._zdec, strict=False):
            yy = int(round(lab_h - (z - z0) * px_per_m))
            txt = "1" if dec == 0 else ("10" if dec == 1 else f"1e{int(dec)}")
            (tw, th), _ = cv2.getTextSize(txt, cv2.FONT_HERSHEY_DUPLEX, 0.6, 1)
            yy = int(np.clip(yy + th // 2, th + 1, lab_h - 2))
            cv2.putText(img, txt, (lab_w - tw - 6, yy), cv2.FONT_HERSHEY_DUPLEX, 0.6, (40, 40, 40), 1, cv2.LINE_AA)
        m.SetObject(self._D("plot/ylabels"), textured_quad(_png(img), lab_w / px_per_m, lab_h / px_per_m))
        m.SetTransform(self._D("plot/ylabels"), RigidTransform([x0 - 0.01 - lab_w / px_per_m / 2, 0.0, z0 + ph / 2]))
        names = ("|s1|", "|s2|") if self.residual == "signed" else ("C1", "C2")
        tol = "tolerance" if self.residual == "signed" else "tolerance^2"
        img1 = text_runs(
            [
                ("control vector vs time (log):  ", (0.1, 0.1, 0.1)),
                (names[0], COMPONENT_COLORS[0]),
                ("   ", (0, 0, 0)),
                (names[1], COMPONENT_COLORS[1]),
                (f"   - - {tol}", (0.35, 0.35, 0.35)),
            ],
            800,
            44,
            scale=0.75,
        )
        m.SetObject(self._D("plot/title"), textured_quad(_png(img1), 800 / 400, 44 / 400))
        m.SetTransform(self._D("plot/title"), RigidTransform([x0 + 1.0, 0.0, z0 + ph + mt / 2]))
        # Decade grid and tolerance line are fixed; the time grid is redrawn with the extent.
        st = np.array([[x0, 0.0, z] for z in self._zdec]).T
        en = np.array([[x0 + pw, 0.0, z] for z in self._zdec]).T
        m.SetLineSegments(self._D("plot/ygrid"), st, en, 1.0, Rgba(0.75, 0.75, 0.75, 1.0))
        tol_v = self.tolerance if self.residual == "signed" else self.tolerance**2
        zt = z0 + ph * (np.clip(np.log10(tol_v), lo, hi) - lo) / (hi - lo)
        xs = np.linspace(x0, x0 + pw, 61)
        m.SetLineSegments(
            self._D("plot/tolerance"),
            np.array([xs[0:-1:2], np.zeros(30), np.full(30, zt)]),
            np.array([xs[1::2], np.zeros(30), np.full(30, zt)]),
            1.5,
            Rgba(0.35, 0.35, 0.35, 1.0),
        )
        box = np.array([[x0, 0, z0], [x0 + pw, 0, z0], [x0 + pw, 0, z0 + ph], [x0, 0, z0 + ph], [x0, 0, z0]]).T
        m.SetLine(self._D("plot/axes"), box, 1.5, Rgba(0.2, 0.2, 0.2, 1.0))
        # Legend board and the phase labels (one per phase; only the current one visible).
        lw_, lh_ = L.legend_size_m
        rows = [("phases", None, (0.1, 0.1, 0.1))] + [(p.label, p.color, (0.1, 0.1, 0.1)) for p in Phase]
        leg = text_image(
            rows, int(lw_ * 500), int(lh_ * 500), bg=(0.97, 0.97, 0.97), scale=0.6, thickness=1, swatch_px=20
        )
        m.SetObject(self._D("legend"), textured_quad(_png(leg), lw_, lh_))
        lx, _, lz = L.legend_centre_D
        m.SetTransform(self._D("legend"), RigidTransform([lx, 0.0, lz]))
        sw, sh = L.label_size_m
        for name in (p.key for p in Phase):
            img = text_image(
                [(f"phase: {name}   --   {phase_label(name)}", phase_color(name), (0.05, 0.05, 0.05))],
                int(sw * 400),
                int(sh * 400),
                bg=_pale(phase_color(name), 0.35),
                scale=1.0,
                thickness=2,
                swatch_px=40,
            )
            path = self._D(f"phase/{name}")
            m.SetObject(path, textured_quad(_png(img), sw, sh))
            m.SetTransform(path, RigidTransform(list(L.label_centre_D)))
            m.SetProperty(path, "visible", False, self._rec_t(0.0))

    # -- per tick -------------------------------------------------------------------------------
    def _on_tick(self, context: Context, event: object | None = None):
        w_tick = time.perf_counter()
        t = context.get_time()
        k = int(round(t / self.period))
        self._t_last = t
        self._ticks += 1
        if k % self._scene_every == 0:
            w0 = time.perf_counter()
            self._update_scene(context, t)
            self._cost["scene"].append(time.perf_counter() - w0)
        if self.show_image and self._grabbed is not None:
            # Drawn one tick after its grab: the tracker's outputs now hold that frame's lights.
            self._update_image(context, *self._grabbed)
            self._grabbed = None
        self._grab_frame(context, t, k)
        if k % self._plot_every == self._plot_offset:
            w0 = time.perf_counter()
            self._draw_plot(t)
            self._cost["plot"].append(time.perf_counter() - w0)
        self._cost["tick"].append(time.perf_counter() - w_tick)
        return EventStatus.Succeeded()

    def _update_scene(self, context: Context, t: float):
        m = self.meshcat
        phase = Phase.from_code(self._phase_in.Eval(context)[0]).key
        rt = self._rec_t(t)
        # Phase: label and patch colour; the plot's bands from the phases seen so far.
        if phase != self._phase:
            if self._phase is not None:
                m.SetProperty(self._D(f"phase/{self._phase}"), "visible", False, rt)
                m.SetProperty(f"{ROOT}/object/p/patch/{self._phase}", "visible", False, rt)
            m.SetProperty(self._D(f"phase/{phase}"), "visible", True, rt)
            m.SetProperty(f"{ROOT}/object/p/patch/{phase}", "visible", True, rt)
            self._phase = phase
            if self._phase_log:
                self._phase_log[-1] = (self._phase_log[-1][0], self._phase_log[-1][1], float(t))
            self._phase_log.append((phase, float(t), float(t) if Phase.from_key(phase).terminal else None))
        # Control vector sample.
        y = self._s.Eval(context) if self.residual == "signed" else self._C.Eval(context)
        self._samples.append((t, float(y[0]), float(y[1])))
        if self.scenario is None:
            return
        # p (object frame) from the ground truth: display only.
        fit = self._fit.Eval(context) or {}
        if self._sp is None or (not self._sp_from_fit and "point_px" in fit):
            if "point_px" in fit and self.q_home is not None:
                self._sp = ground_truth.rim_point_for_pixel(self.scenario, self.camera, self.q_home, fit["point_px"])
                self._sp_from_fit = True
            else:
                self._sp = ground_truth.head_apex(self.scenario)
            # a mesh with no normal at p (ground_truth.SurfacePoint.note): p drawn, the patch untilted
            n = self._sp.n_O if np.all(np.isfinite(self._sp.n_O)) else np.array([0.0, 0.0, 1.0])
            m.SetTransform(f"{ROOT}/object/p", RigidTransform(RotationMatrix.MakeFromOneVector(n, 2), self._sp.p_O), rt)
        q = self._q.Eval(context)[:6]
        T = ground_truth.object_pose(self.scenario, q)
        X_WO = RigidTransform(T)
        m.SetTransform(f"{ROOT}/object", X_WO, rt)
        p_W = X_WO.multiply(self._sp.p_O)
        c = self._place_camera(t, rt).translation()
        d = p_W - c
        dist = float(np.linalg.norm(d))
        m.SetTransform(f"{ROOT}/view_ray", RigidTransform(RotationMatrix.MakeFromOneVector(d, 2), c), rt)
        m.SetProperty(f"{ROOT}/view_ray/scaled", "scale", [1.0, 1.0, dist], rt)

    def _place_camera(self, t: float, rt: float | None) -> RigidTransform:
        """The camera's pose at t (a bump moves it, issue 14 fault 2): the camera drawn at the
        start is moved there as one piece (its parent path's transform, which Meshcat animates,
        so the replay shows the bump too: its first key frame is the pose at the start). Returns
        X_WC at t."""
        X_WC = camera_at(self.scenario, self.camera, t).X_WC
        moved = not X_WC.IsExactlyEqualTo(self.camera.X_WC)
        if moved != self._camera_moved:
            self.meshcat.SetTransform(f"{ROOT}/camera", X_WC.multiply(self.camera.X_WC.inverse()), rt)
            self._camera_moved = moved
        return X_WC

    def _grab_frame(self, context: Context, t: float, k: int) -> None:
        """On image ticks, keep a downscaled copy of the camera frame that the tracker reads at
        this time, to be drawn on the next tick."""
        if self.show_image and k % self._image_every == 0 and t != self._t_grab:
            self._t_grab = t
            w0 = time.perf_counter()
            img = self._image.Eval(context)
            if img.width() > 0 and img.height() > 0:
                W, H = self.L.image_px
                self._grabbed = (
                    t,
                    cv2.resize(np.asarray(img.data)[:, :, :3], (W, H), interpolation=cv2.INTER_AREA),
                    img.width(),
                )
            self._cost["render_wait"].append(time.perf_counter() - w0)

    def _update_image(self, context: Context, t: float, small: bool, full_width: bool):
        w1 = time.perf_counter()
        W, H = self.L.image_px
        k = W / full_width
        uv = self._uv.Eval(context).reshape(-1, 2)
        valid = self._valid.Eval(context) > 0.5
        for (u, v), ok in zip(uv, valid, strict=False):
            if ok and np.isfinite(u) and np.isfinite(v):
                p = (int(round((u + 0.5) * k - 0.5)), int(round((v + 0.5) * k - 0.5)))
                cv2.drawMarker(small, p, (60, 255, 60), cv2.MARKER_CROSS, 14, 1, cv2.LINE_AA)
        fit = self._fit.Eval(context) or {}
        if "point_px" in fit:
            u, v = fit["point_px"]
            p = np.array([(u + 0.5) * k - 0.5, (v + 0.5) * k - 0.5])
            cv2.circle(small, tuple(int(round(a)) for a in p), 6, (255, 230, 30), 1, cv2.LINE_AA)
            tg = np.asarray(fit.get("tangent", [np.nan, np.nan]), float)
            if np.all(np.isfinite(tg)) and np.linalg.norm(tg) > 0:
                tg = tg / np.linalg.norm(tg) * 0.15 * W
                a, b = (p - tg).round().astype(int), (p + tg).round().astype(int)
                cv2.line(small, tuple(a), tuple(b), (255, 230, 30), 1, cv2.LINE_AA)
        phase = Phase.from_code(self._phase_in.Eval(context)[0]).key
        cv2.putText(
            small, f"t = {t:5.1f} s   {phase}", (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (230, 230, 230), 1, cv2.LINE_AA
        )
        mesh = textured_quad(_jpg(small), *self.L.image_size_m, ext=".jpg")
        m = self.meshcat
        cx, _, cz = self.L.image_centre_D
        if self.record:
            path = self._D(f"image/frames/f{len(self._frames):04d}")
            m.SetObject(path, mesh)
            m.SetTransform(path, RigidTransform([cx, 0.0, cz]))
            m.SetProperty(path, "visible", False, 0.0)
            m.SetProperty(path, "visible", True, t)
            if self._frames:
                m.SetProperty(self._frames[-1][0], "visible", False, t)
            self._frames.append((path, t))
        else:
            path = self._D("image/live")
            m.SetObject(path, mesh)
            m.SetTransform(path, RigidTransform([cx, 0.0, cz]))
        self._cost["image"].append(time.perf_counter() - w1)

    # -- plot -----------------------------------------------------------------------------------
    def _xz(self, t: float, v: np.ndarray):
        x0, z0, pw, ph = self.L.plot_rect_D
        lo, hi = self.y_range
        with np.errstate(divide="ignore", invalid="ignore"):
            lv = np.log10(np.abs(v))
        lv = np.where(np.isfinite(lv), np.clip(lv, lo, hi), np.where(np.abs(v) == 0, lo, np.nan))
        return x0 + pw * np.asarray(t) / self._extent, z0 + ph * (lv - lo) / (hi - lo)

    def _draw_plot(self, t: float, final: bool = False):
        m = self.meshcat
        extent = _nice_extent(t) if not final else float(max(1.0, t))
        if self._extent is None or t > self._extent - 1.0 or final:
            self._extent = extent
            self._draw_time_axis()
            self._phase_log_len = -1
        if len(self._phase_log) != self._phase_log_len or final:
            self._draw_bands(t)
            self._phase_log_len = len(self._phase_log)
        if not self._samples:
            return
        S = np.asarray(self._samples)
        for i in (0, 1):
            x, z = self._xz(S[:, 0], S[:, 1 + i])
            pts = np.vstack([x, np.full_like(x, -0.004 * (i + 1)), z])
            a, b = _segments(pts)
            path = self._D(f"plot/curve{i + 1}")
            if a.shape[1]:
                m.SetLineSegments(path, a, b, 3.0, _rgba(COMPONENT_COLORS[i]))

    def _draw_time_axis(self):
        m = self.meshcat
        x0, z0, pw, ph = self.L.plot_rect_D
        ext = self._extent
        step = 5.0 if ext <= 40 else (10.0 if ext <= 100 else 20.0)
        ticks = np.arange(0.0, ext + 1e-9, step)
        xs = x0 + pw * ticks / ext
        m.SetLineSegments(
            self._D("plot/xgrid"),
            np.array([xs, np.zeros_like(xs), np.full_like(xs, z0)]),
            np.array([xs, np.zeros_like(xs), np.full_like(xs, z0 + ph)]),
            1.0,
            Rgba(0.8, 0.8, 0.8, 1.0),
        )
        px_per_m = 500
        wpx, hpx = int(round((pw + 0.2) * px_per_m)), int(round(0.13 * px_per_m))
        img = np.full((hpx, wpx, 3), 255, np.uint8)
        for tk, x in zip(ticks, xs, strict=False):
            txt = f"{tk:g}"
            (tw, th), _ = cv2.getTextSize(txt, cv2.FONT_HERSHEY_DUPLEX, 0.6, 1)
            xp = int(round((x - x0 + 0.1) * px_per_m - tw / 2))
            cv2.putText(img, txt, (xp, th + 4), cv2.FONT_HERSHEY_DUPLEX, 0.6, (40, 40, 40), 1, cv2.LINE_AA)
        txt = "time (s)"
        (tw, th), _ = cv2.getTextSize(txt, cv2.FONT_HERSHEY_DUPLEX, 0.7, 1)
        cv2.putText(img, txt, ((wpx - tw) // 2, hpx - 6), cv2.FONT_HERSHEY_DUPLEX, 0.7, (40, 40, 40), 1, cv2.LINE_AA)
        m.SetObject(self._D("plot/xlabels"), textured_quad(_png(img), wpx / px_per_m, hpx / px_per_m))
        m.SetTransform(self._D("plot/xlabels"), RigidTransform([x0 + pw / 2, 0.0, z0 - 0.015 - hpx / px_per_m / 2]))

    def _draw_bands(self, t: float):
        m = self.meshcat
        x0, z0, pw, ph = self.L.plot_rect_D
        m.Delete(self._D("plot/bands"))
        for i, (name, a, b) in enumerate(self._phase_log):
            b = t if b is None else b
            if Phase.from_key(name).terminal:
                continue
            a, b = max(0.0, a), min(b, self._extent)
            w = pw * (b - a) / self._extent
            if w <= 1e-4:
                continue
            path = self._D(f"plot/bands/b{i:02d}")
            m.SetObject(path, flat_quad(_pale(phase_color(name), 0.22), w, ph))
            m.SetTransform(path, RigidTransform([x0 + pw * a / self._extent + w / 2, 0.008, z0 + ph / 2]))

    # -- end of run -----------------------------------------------------------------------------
    def finalize(self) -> None:
        """After the run: draw the complete plot at its final time scale and, when recording, the
        animated cover and cursor that reveal it in step with the replay. Idempotent."""
        if self._finalized:
            return
        self._finalized = True
        t_end = max(self._t_last, self.period)
        self._phase_log = [(n, a, t_end if b is None else b) for n, a, b in self._phase_log]
        self._draw_plot(t_end, final=True)
        if not self.record:
            return
        m = self.meshcat
        x0, z0, pw, ph = self.L.plot_rect_D
        cover = self._D("plot/cover")
        m.SetObject(f"{cover}/scaled/box", flat_quad((1.0, 1.0, 1.0), 1.0, ph + 0.01))
        m.SetTransform(f"{cover}/scaled/box", RigidTransform([-0.5, 0.0, 0.0]))
        m.SetTransform(cover, RigidTransform([x0 + pw + 0.004, -0.02, z0 + ph / 2]))
        cursor = self._D("plot/cursor")
        m.SetObject(cursor, Box(0.006, 0.004, ph), Rgba(0.3, 0.3, 0.3, 1.0))
        times = np.append(np.arange(0.0, t_end, 0.1), t_end)
        for tk in times:
            frac = float(np.clip(1.0 - tk / self._extent, 1e-4, 1.0))
            m.SetProperty(f"{cover}/scaled", "scale", [pw * frac + 0.008, 1.0, 1.0], tk)
            m.SetTransform(cursor, RigidTransform([x0 + pw * (1.0 - frac), -0.024, z0 + ph / 2]), tk)


# ---------------------------------------------------------------------------------------------
class Recorder:
    """Meshcat for one re-orientation run: live (pass a Meshcat) and/or recorded into a replay.

    Use: `rec = Recorder(meshcat, record=True, scenario=s)`; pass `rec.hook` as `diagram_hook` and
    `rec.start` as `before_run` of `run_reorientation`; afterwards `rec.static_html()`."""

    def __init__(
        self,
        meshcat: Meshcat | None = None,
        record: bool = True,
        scenario: Scenario | None = None,
        show_image: bool = True,
        layout: Layout | None = None,
    ):
        if meshcat is None and record:
            # Private server for the offline replay only: bound to localhost, nobody watches it.
            meshcat = Meshcat(MeshcatParams(host="localhost", show_stats_plot=False))
        self.meshcat = meshcat
        self.record = bool(record)
        self.scenario = scenario
        self.show_image = show_image
        self.layout = layout
        self.visualizer = None
        self.decorations = None
        self._started = False
        self._published = False

    def hook(self, builder: DiagramBuilder, d: ReorientationDiagram) -> None:
        """A `diagram_hook`: adds the MeshcatVisualizer and the SceneDecorations to `builder`."""
        if self.meshcat is None:
            return
        self.visualizer = MeshcatVisualizer.AddToBuilder(
            builder,
            d.station.GetOutputPort("query_object"),
            self.meshcat,
            MeshcatVisualizerParams(publish_period=1.0 / 30.0),
        )
        p = d.supervisor.p
        dec = SceneDecorations(
            self.meshcat,
            d.camera,
            n_lights=p.n_lights,
            period=p.period,
            scenario=self.scenario,
            q_home=d.q0,
            residual=p.residual,
            tolerance=p.tolerance,
            record=self.record,
            show_image=self.show_image,
            layout=self.layout,
        )
        dec.set_name("scene_decorations")
        builder.AddSystem(dec)
        builder.Connect(d.station.GetOutputPort("plant_state"), dec.GetInputPort("plant_state"))
        # The frame as the tracker and Step 3 see it, camera noise included.
        builder.Connect(d.image_noise.GetOutputPort("color_image"), dec.GetInputPort("color_image"))
        builder.Connect(d.sequencer.GetOutputPort("phase"), dec.GetInputPort("phase"))
        builder.Connect(d.supervisor.GetOutputPort("tangent_fit"), dec.GetInputPort("tangent_fit"))
        builder.Connect(d.evaluator.GetOutputPort("c_functions"), dec.GetInputPort("c_functions"))
        builder.Connect(d.evaluator.GetOutputPort("signed_residuals"), dec.GetInputPort("signed_residuals"))
        builder.Connect(d.tracker.GetOutputPort("light_uv"), dec.GetInputPort("light_uv"))
        builder.Connect(d.tracker.GetOutputPort("light_valid"), dec.GetInputPort("light_valid"))
        self.decorations = dec
        self._started = self._published = False

    def start(self, d: ReorientationDiagram | None = None) -> None:
        """Before the simulation (a `before_run`): start the visualizer's recording."""
        if self.record and self.visualizer is not None and not self._started:
            self.meshcat.DeleteRecording()  # a reused Meshcat may hold an earlier run's frames
            self.visualizer.StartRecording(set_transforms_while_recording=True)
            self._started = True

    def finish(self) -> None:
        """After the simulation: complete the plot, stop and publish the recording. Idempotent."""
        if self.decorations is not None:
            self.decorations.finalize()
        if self.record and self._started and not self._published:
            self.visualizer.StopRecording()
            self.visualizer.PublishRecording()
            self._published = True

    def static_html(self) -> str:
        """The self-contained replay (publishes the recording first if needed)."""
        self.finish()
        return self.meshcat.StaticHtml()

    def stats(self) -> dict:
        return {} if self.decorations is None else self.decorations.stats()


__all__ = [
    "start_meshcat",
    "Recorder",
    "SceneDecorations",
    "textured_quad",
    "flat_quad",
    "text_image",
    "text_runs",
    "Layout",
]
