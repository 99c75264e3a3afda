"""The scene: a TOML description of one experiment.

A scene file (``scene.toml`` next to the frames, or ``--scene PATH``) is merged
over the defaults of the frozen dataclasses below, and command-line flags (or
keyword overrides in Python) are merged over the file. Unknown sections and
keys are rejected with an error naming the file and key. Relative paths in the
scene (``mask``, ``frame_times``, ``mechanics.file``) are resolved against the
scene file's folder.

Every key can be overridden by its bare name (``threshold=0.4``,
``center_px=(10, 20)``): key names are unique across sections.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from .errors import InputError

__all__ = [
    "Camera",
    "Cell",
    "Analysis",
    "DensityOptions",
    "Mechanics",
    "Protocol",
    "ModelSection",
    "Scene",
    "load_scene",
    "find_scene",
]


def _positive(value, name: str, where: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{where}: {name} must be a number, got {value!r}") from None
    if not math.isfinite(v) or v <= 0:
        raise InputError(f"{where}: {name} must be a positive finite number, got {value!r}")
    return v


def _finite(value, name: str, where: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{where}: {name} must be a number, got {value!r}") from None
    if not math.isfinite(v):
        raise InputError(f"{where}: {name} must be finite, got {value!r}")
    return v


def _int(value, name: str, where: str, *, minimum: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or int(value) != value:
        raise InputError(f"{where}: {name} must be an integer, got {value!r}")
    if value < minimum:
        raise InputError(f"{where}: {name} must be >= {minimum}, got {value!r}")
    return int(value)


@dataclass(frozen=True)
class Camera:
    """``[camera]``: how the surface is imaged."""

    #: size of one pixel on the sample surface, micrometres (None: pixels only)
    pixel_size_um: float | None = None
    #: time between frames, seconds (the paper's camera runs at 0.1 Hz)
    frame_interval_s: float = 10.0
    #: optional CSV of per-frame times (overrides frame_interval_s)
    frame_times: str | None = None

    def validate(self, where: str) -> Camera:
        px = None if self.pixel_size_um is None else _positive(self.pixel_size_um, "pixel_size_um", where)
        dt = _positive(self.frame_interval_s, "frame_interval_s", where)
        return dataclasses.replace(self, pixel_size_um=px, frame_interval_s=dt)


@dataclass(frozen=True)
class Cell:
    """``[cell]``: geometry of the Couette cell in the image."""

    #: the cell axis in full-frame pixel coordinates (x = column, y = row)
    center_px: tuple[float, float] | None = None
    #: vane radius R0, mm
    r_inner_mm: float | None = None
    #: cell radius R, mm
    r_outer_mm: float | None = None

    def validate(self, where: str) -> Cell:
        c = self.center_px
        if c is not None:
            if not isinstance(c, (list, tuple)) or len(c) != 2:
                raise InputError(f"{where}: center_px must be [x, y] in pixels, got {c!r}")
            c = (_finite(c[0], "center_px[0]", where), _finite(c[1], "center_px[1]", where))
        ri = None if self.r_inner_mm is None else _finite(self.r_inner_mm, "r_inner_mm", where)
        ro = None if self.r_outer_mm is None else _positive(self.r_outer_mm, "r_outer_mm", where)
        if ri is not None and ri < 0:
            raise InputError(f"{where}: r_inner_mm must be >= 0, got {ri!r}")
        if ri is not None and ro is not None and not ri < ro:
            raise InputError(f"{where}: r_inner_mm ({ri}) must be smaller than r_outer_mm ({ro})")
        return dataclasses.replace(self, center_px=c, r_inner_mm=ri, r_outer_mm=ro)


@dataclass(frozen=True)
class Analysis:
    """``[analysis]``: correlation boxes and hot-spot detection."""

    #: side of the square correlation boxes, pixels
    box_px: int = 16
    #: a box is hot where g_I < threshold
    threshold: float = 0.5
    #: smallest hot spot kept, in boxes
    min_boxes: int = 1
    #: 4 or 8 connectivity of hot boxes
    connectivity: int = 8
    #: optional mask image: nonzero pixels are analysed
    mask: str | None = None
    #: a pair whose valid boxes are hot in more than this fraction is excluded
    exclude_fraction: float = 0.5

    def validate(self, where: str) -> Analysis:
        box = _int(self.box_px, "box_px", where, minimum=2)
        thr = _finite(self.threshold, "threshold", where)
        if not -1.0 < thr <= 1.0:
            raise InputError(f"{where}: threshold must lie in (-1, 1], got {thr!r}")
        mb = _int(self.min_boxes, "min_boxes", where, minimum=1)
        conn = _int(self.connectivity, "connectivity", where)
        if conn not in (4, 8):
            raise InputError(f"{where}: connectivity must be 4 or 8, got {conn!r}")
        ef = _finite(self.exclude_fraction, "exclude_fraction", where)
        if not 0.0 < ef <= 1.0:
            raise InputError(f"{where}: exclude_fraction must lie in (0, 1], got {ef!r}")
        return dataclasses.replace(
            self, box_px=box, threshold=thr, min_boxes=mb, connectivity=conn, exclude_fraction=ef
        )


@dataclass(frozen=True)
class DensityOptions:
    """``[density]``: binning of hot spots into annuli and time windows."""

    #: width of the annuli, mm
    annulus_mm: float = 5.0
    #: length of the time windows, s
    window_s: float = 5000.0
    #: start of the first window, s
    start_s: float = 0.0

    def validate(self, where: str) -> DensityOptions:
        return dataclasses.replace(
            self,
            annulus_mm=_positive(self.annulus_mm, "annulus_mm", where),
            window_s=_positive(self.window_s, "window_s", where),
            start_s=_finite(self.start_s, "start_s", where),
        )


@dataclass(frozen=True)
class Mechanics:
    """``[mechanics]``: optional mechanical log (CSV) of strain or vane angle."""

    #: CSV file with a time column and a strain or angle column
    file: str | None = None
    #: name of the time column (s)
    time_column: str = "t_s"
    #: name of the strain column (dimensionless), or None
    strain_column: str | None = None
    #: name of the vane-angle column (rad), or None
    angle_column: str | None = None

    def validate(self, where: str) -> Mechanics:
        return self


@dataclass(frozen=True)
class Protocol:
    """``[protocol]``: the imposed stress, in physical units."""

    #: mean stress at the vane, Pa
    sigma0_pa: float | None = None
    #: modulation amplitude, Pa
    delta_pa: float = 0.0
    #: modulation frequency, Hz
    f_sigma_hz: float = 0.0
    #: "triangular", "sinusoidal" or "none"
    waveform: str = "none"
    #: time at which the modulation starts, s
    modulation_start_s: float = 0.0

    def validate(self, where: str) -> Protocol:
        if self.waveform not in ("triangular", "sinusoidal", "none"):
            raise InputError(
                f"{where}: waveform must be 'triangular', 'sinusoidal' or 'none', got {self.waveform!r}"
            )
        s0 = None if self.sigma0_pa is None else _finite(self.sigma0_pa, "sigma0_pa", where)
        d = _finite(self.delta_pa, "delta_pa", where)
        fs = _finite(self.f_sigma_hz, "f_sigma_hz", where)
        if d < 0 or fs < 0:
            raise InputError(f"{where}: delta_pa and f_sigma_hz must be >= 0")
        return dataclasses.replace(
            self,
            sigma0_pa=s0,
            delta_pa=d,
            f_sigma_hz=fs,
            modulation_start_s=_finite(self.modulation_start_s, "modulation_start_s", where),
        )


@dataclass(frozen=True)
class ModelSection:
    """``[model]``: the fluidity model's parameters, in physical units."""

    #: ageing parameter a (dimensionless)
    a: float = 1.0
    #: dynamical threshold sigma_D, Pa
    sigma_d_pa: float | None = None
    #: initial fluidity, dimensionless
    f0: float = 1.0
    #: seconds per dimensionless time unit
    time_scale_s: float | None = None

    def validate(self, where: str) -> ModelSection:
        return dataclasses.replace(
            self,
            a=_positive(self.a, "a", where),
            sigma_d_pa=None if self.sigma_d_pa is None else _positive(self.sigma_d_pa, "sigma_d_pa", where),
            f0=_positive(self.f0, "f0", where),
            time_scale_s=None
            if self.time_scale_s is None
            else _positive(self.time_scale_s, "time_scale_s", where),
        )


_SECTIONS: dict[str, type] = {
    "camera": Camera,
    "cell": Cell,
    "analysis": Analysis,
    "density": DensityOptions,
    "mechanics": Mechanics,
    "protocol": Protocol,
    "model": ModelSection,
}

# key -> section, for flat overrides (key names are unique across sections)
_KEY_SECTION: dict[str, str] = {}
for _sec, _cls in _SECTIONS.items():
    for _f in fields(_cls):
        assert _f.name not in _KEY_SECTION, _f.name
        _KEY_SECTION[_f.name] = _sec
# the file key of [mechanics] is overridden as "mechanics"
_KEY_SECTION["mechanics"] = "mechanics"
del _KEY_SECTION["file"]

_PATH_KEYS = {("camera", "frame_times"), ("analysis", "mask"), ("mechanics", "file")}


@dataclass(frozen=True)
class Scene:
    """A resolved, validated scene.

    Attributes are one frozen dataclass per TOML section. ``source`` is the
    scene file (None when built from defaults and overrides only).
    """

    camera: Camera = field(default_factory=Camera)
    cell: Cell = field(default_factory=Cell)
    analysis: Analysis = field(default_factory=Analysis)
    density: DensityOptions = field(default_factory=DensityOptions)
    mechanics: Mechanics = field(default_factory=Mechanics)
    protocol: Protocol = field(default_factory=Protocol)
    model: ModelSection = field(default_factory=ModelSection)
    source: str | None = None

    @property
    def has_geometry(self) -> bool:
        """True when positions can be given in mm relative to the cell axis."""
        return self.cell.center_px is not None and self.camera.pixel_size_um is not None

    @property
    def has_radii(self) -> bool:
        """True when the annulus r_inner..r_outer is known as well."""
        return self.has_geometry and self.cell.r_inner_mm is not None and self.cell.r_outer_mm is not None

    def with_overrides(self, **overrides: Any) -> Scene:
        """Return a new scene with bare-named keys replaced (None values are ignored)."""
        by_section: dict[str, dict[str, Any]] = {}
        for key, value in overrides.items():
            if value is None:
                continue
            if key not in _KEY_SECTION:
                raise InputError(f"unknown scene key {key!r} (known: {', '.join(sorted(_KEY_SECTION))})")
            sec = _KEY_SECTION[key]
            name = "file" if key == "mechanics" else key
            if isinstance(value, Path):
                value = str(value)
            by_section.setdefault(sec, {})[name] = value
        new = self
        for sec, values in by_section.items():
            part = dataclasses.replace(getattr(new, sec), **values)
            new = dataclasses.replace(new, **{sec: part})
        return new.validated("command line" if self.source is None else self.source)

    def validated(self, where: str = "scene") -> Scene:
        """Validate every section; raise :class:`InputError` naming ``where``."""
        parts = {sec: getattr(self, sec).validate(where) for sec in _SECTIONS}
        return dataclasses.replace(self, **parts)

    def to_dict(self) -> dict[str, Any]:
        """The scene as nested plain dicts (JSON-serialisable), for provenance."""
        out: dict[str, Any] = {sec: dataclasses.asdict(getattr(self, sec)) for sec in _SECTIONS}
        out["source"] = self.source
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any], *, where: str = "scene", base_dir: Path | None = None) -> Scene:
        """Build a scene from nested dicts as read from TOML (unknown keys rejected)."""
        parts: dict[str, Any] = {}
        for sec, values in data.items():
            if sec == "source":
                continue
            if sec not in _SECTIONS:
                raise InputError(f"{where}: unknown scene section [{sec}] (known: {', '.join(_SECTIONS)})")
            if not isinstance(values, dict):
                raise InputError(f"{where}: [{sec}] must be a table")
            cls_ = _SECTIONS[sec]
            known = {f.name for f in fields(cls_)}
            for key in values:
                if key not in known:
                    raise InputError(
                        f"{where}: unknown key {key!r} in [{sec}] (known: {', '.join(sorted(known))})"
                    )
            vals = dict(values)
            for psec, pkey in _PATH_KEYS:
                if psec == sec and vals.get(pkey) is not None and base_dir is not None:
                    p = Path(str(vals[pkey]))
                    vals[pkey] = str(p if p.is_absolute() else (base_dir / p))
            if sec == "cell" and isinstance(vals.get("center_px"), list):
                vals["center_px"] = tuple(vals["center_px"])
            parts[sec] = cls_(**vals)
        return cls(**parts, source=data.get("source")).validated(where)


def load_scene(path: str | Path) -> Scene:
    """Read and validate a scene TOML file.

    Raises
    ------
    InputError
        If the file is missing, not valid TOML, or has unknown or invalid keys.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"scene file {path}: not found")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"scene file {path}: not valid TOML ({exc})") from None
    data["source"] = str(path)
    return Scene.from_dict(data, where=f"scene file {path}", base_dir=path.parent)


def find_scene(frames: str | Path) -> Path | None:
    """Return ``scene.toml`` next to the frames (folder, stack or glob), if any."""
    p = Path(frames)
    folder = p if p.is_dir() else p.parent
    candidate = folder / "scene.toml"
    return candidate if candidate.is_file() else None
