"""The one table of settings: every option of every command is one ``Field`` row.

From ``FIELDS`` come the command line of each subcommand (``add_arguments``, and back again for
worker processes: ``to_argv``), the settings dataclasses (``settings_class``), the Caustics panel's
properties (``addon/ui/props.py``), the fingerprint of a frame's pixels (``pixel_fields``) and
the per-field input checks (``check_fields``), run once per command. A new setting is one row here;
``Field.stage`` documents which stage reads it.

Pure Python (no ``bpy``): the panel reads ``Field.panel`` and makes the Blender properties.
"""

import argparse
import math
from dataclasses import dataclass, field, make_dataclass

from ..core.errors import CausticInputError
from ..core.frame_spec import frame_spec, is_frame_spec, parse_frame_spec
from ..core.occlusion.shadows import S_MIN
from ..core.planning.plan import FORCEABLE, parse_force
from ..core.receivers.cpu_irradiance import MODES
from ..core.water.volume_grid import DEFAULT_VOXEL

COMMANDS = ("bake", "render", "report")
SCENE = COMMANDS  # what every command shares (and the viewport preview reads from the panel)
ADAPTIVE_REFINE_K = 3  # `--refine auto`: adaptive refinement with K = 3 where it refines
MAX_REFINE = 8
MAX_TEXTURE_SIZE = 16384  # texels or pixels a side, for bakes (× samples) and renders
MAX_SAMPLES = 16
MAX_WORKERS = 64
MAX_AMBIENT = 1e30  # W/m²: K_a + E must stay within float32 (3.4e38) on the GPU
BACKENDS = ("auto", "cpu", "gpu")
INTEGRATIONS = ("exact", "points")
NORMALS = ("auto", "mesh", "split", "cubic")
PASSES = ("irradiance", "shaded", "shafts")
CULLING = ("hierarchical", "flat", "none")
CYCLES_CHOICES = ("auto", "mnee", "path", "both", "none")
REFERENCE_SURFACES = ("flat", "smooth")


@dataclass(frozen=True)
class Field:
    """One setting.

    name: the attribute on the settings objects; kind: ``str``, ``int``, ``float``, ``bool``,
    ``choice``, ``names`` (a comma-separated list of object names), ``frames`` (a frame spec on the
    command line, a tuple of frames in the settings), ``force`` (planner stages) or ``refine`` (K,
    or ``auto`` on the command line); default: ``REQUIRED`` when the command must be given it;
    commands: the subcommands that take it; flag: the command-line flag (None: not on the command
    line; a bool that defaults to True is switched off with ``off_flag``); label: how messages name
    it; low/high: inclusive limits (numbers); allow_none: None is a valid value (meaning: the
    scene's); pixels: it changes a bake's pixels (part of every frame's fingerprint); stage: which
    stage reads it (``roles``, ``frame``, ``draw``, ``output``, ``job``, ``report``, ``preview``: the viewport's
    display only, ``commands=()``); panel: the
    Caustics panel property's options (None: not on the panel).
    """

    name: str
    kind: str
    default: object
    help: str
    commands: tuple = SCENE
    flag: str = None
    off_flag: str = None
    metavar: str = None
    label: str = None
    choices: tuple = ()
    low: float = None
    high: float = None
    allow_none: bool = False
    pixels: bool = False
    stage: str = "frame"
    panel: dict = None
    worker: bool = True  # passed on to worker processes (``to_argv``)

    @property
    def what(self):
        return self.label or self.name.replace("_", " ")


REQUIRED = object()


def _f(name, kind, default, help, **options):
    flag = options.pop("flag", "--" + name.replace("_", "-"))
    return Field(name, kind, default, help, flag=flag, **options)


FIELDS = (
    # Roles: which objects play which part (None: Caustic Roles, then auto-detection).
    _f("scene", "str", None, "the scene of the file to use (default: the file's active scene)", metavar="NAME",
       allow_none=True, stage="roles"),
    _f("water", "str", None, "the water surface object (default: its Caustic Role, then a mesh with a glass or "
       "refracting material, then a mesh named 'water')", metavar="NAME", allow_none=True, stage="roles"),
    _f("receivers", "names", None, "the objects to bake into (default: the meshes with UVs that reach below the "
       "water)", metavar="NAME,NAME", allow_none=True, stage="roles"),
    _f("light", "str", None, "the sun, point or spot light (default: the panel's Light, else the scene's only one)",
       metavar="NAME", allow_none=True, stage="roles"),
    _f("ior", "float", None, "the water's index of refraction (default: its material's IOR, else the panel's "
       "Water IOR)", label="water IOR", low=1.0, allow_none=True, stage="roles",
       panel={"name": "Water IOR", "default": 1.333, "min": 1.0, "max": 3.0, "precision": 4, "passed": False,
              "description": "Index of refraction of the water (dimensionless), used where the water's material "
                             "(Glass, Refraction or Principled BSDF) has no IOR of its own"}),
    # The frame build.
    _f("mode", "choice", "auto", "vector (exact on walls), intensity (flat-water cosine), auto (intensity where it "
       "equals vector within 0.1%%, per frame; see --explain)", choices=("auto", *MODES), pixels=True, stage="draw",
       panel={"name": "Mode", "items": MODES, "redraw": True,
              "description": "How the beams' light is turned into irradiance on a surface"}),
    _f("light_scale", "float", 1.0, "multiply the light's strength (default 1)", metavar="X", low=0.0, pixels=True,
       panel={"name": "Light Scale", "soft_max": 10.0, "precision": 3,
              "description": "Multiplies the light's strength for the caustics, in the preview and the bake "
                             "(1: the light's own W/m² or W)"}),
    _f("normals", "choice", "auto", "the water's normals: auto (custom split normals where present, else the cubic "
       "fit), mesh (Blender's vertex normals), split, cubic", label="normals", choices=NORMALS, pixels=True,
       panel={"name": "Water Normals", "labels": {"auto": "Auto", "mesh": "Mesh", "split": "Split Normals",
                                                   "cubic": "Cubic Fit"},
              "description": "The water's normals the light is refracted by"}),
    _f("refine", "refine", 1, f"split each water triangle into K×K beams over its smooth patch (default 1); auto: "
       f"--refine {ADAPTIVE_REFINE_K} --refine-adaptive", metavar="K|auto", low=1, high=MAX_REFINE, pixels=True,
       panel={"name": "Refine", "description": "Split every water triangle into K×K beams over its smooth (PN) "
                                               "patch (K² times the beams)"}),
    _f("refine_adaptive", "bool", False, "refine only the triangles whose beams converge at the receivers",
       label="adaptive refinement", pixels=True,
       panel={"name": "Adaptive", "description": "Refine only where beams converge at the receivers' depths"}),
    _f("shadows", "bool", True, "", flag=None, off_flag="--no-shadows", pixels=True,
       panel={"name": "Shadows", "description": "Occluders above the water and objects under it cast shadows "
                                                "in the caustics"}),
    _f("reflections", "bool", True, "", flag=None, off_flag="--no-reflections", pixels=True, stage="roles",
       panel={"name": "Reflections", "description": "The light the water mirrors: reflected caustics on receivers "
                                                    "above the water (walls, hulls, ceilings)"}),
    _f("shadow_tolerance", "float", S_MIN, f"hierarchical shadow culling: drop the beams of water regions "
       f"shadowed more than this fraction (1: never; default {S_MIN})", metavar="S_MIN",
       label="shadow tolerance S_min", low=0.0, high=1.0, pixels=True,
       panel={"name": "Shadow Culling S_min", "subtype": "FACTOR",
              "description": "Hierarchical shadow culling: drop the beams of water regions shadowed more than "
                             f"this fraction (1: never; the paper's default {S_MIN})"}),
    _f("energy_cull", "float", 0.0, "leave out the dimmest beams holding at most this fraction of the frame's light "
       "(0: none; the flux left out is recorded, and bounds the images' rel-L1)", metavar="FRACTION", low=0.0,
       high=0.5, pixels=True),
    _f("absorption", "rgb", None, "the water's absorption σ_a in 1/m, one value or R,G,B (default: its material's "
       "volume, else 0: clear; pure water ≈ 0.45,0.07,0.02)", metavar="R,G,B", allow_none=True, stage="draw"),
    _f("scattering", "rgb", None, "the water's scattering σ_s in 1/m, one value or R,G,B: light shafts in renders, "
       "dimmer caustics (default: its material's volume, else 0)", metavar="R,G,B", allow_none=True, stage="draw"),
    _f("anisotropy", "float", None, "Henyey–Greenstein g of the scattering, in (-1, 1) (default: its material's, "
       "else 0: isotropic; water ≈ 0.8–0.9)", metavar="G", low=-1.0, high=1.0, allow_none=True, stage="draw"),
    # The live preview only (no command takes them: the panel's rows, read by ``ui.viewport``).
    _f("preview_shafts", "bool", True, "", commands=(), flag=None, stage="preview",
       panel={"name": "Light Shafts", "description": "Draw the light shafts of a scattering water (its material's "
                                                     "Principled Volume) over the caustics in the viewport"}),
    _f("shaft_strength", "float", 1.0, "", commands=(), flag=None, low=0.0, stage="preview",
       label="shaft strength",
       panel={"name": "Shaft Strength", "soft_max": 10.0, "precision": 2, "redraw": True,
              "description": "Multiplies the light shafts drawn in the viewport (1: physical, W·m⁻²·sr⁻¹)"}),
    _f("force", "force", (), "run planner stages even where they change nothing: " + ", ".join(FORCEABLE)
       + ", or all", metavar="STAGE,…"),
    _f("explain", "bool", False, "print each frame's plan (what ran, what was left out and why)", stage="job"),
    # bake
    _f("frames", "frames", REQUIRED, "frames to bake: 1-250, 7, or a list such as 1,5,10-20 (negative frames "
       "allowed)", commands=("bake",), metavar="SPEC", stage="job"),
    _f("step", "int", 1, "every N-th frame of each range", commands=("bake",), metavar="N", low=1, stage="job",
       worker=False, label="--step"),
    _f("out_dir", "str", REQUIRED, "the folder the bake writes into", commands=("bake",), flag="--out",
       metavar="DIR", stage="output"),
    _f("resolution", "int", 512, "texels a side of each receiver's texture (default 512)", commands=("bake",),
       metavar="PX", low=1, high=MAX_TEXTURE_SIZE, pixels=True, stage="draw",
       panel={"name": "Bake Resolution", "min": 8, "subtype": "PIXEL", "update": False,
              "description": "Baked texture size in texels a side (square, per receiver)"}),
    _f("backend", "choice", "auto", "auto (default): the GPU where a hardware GPU draws, else the CPU; gpu: the GPU "
       "wherever Blender's gpu module can draw (else cpu with a warning); cpu", commands=("bake",),
       choices=BACKENDS, stage="draw"),
    _f("integration", "choice", "exact", "exact (default): each texel the mean irradiance over its patch of "
       "surface; points: the mean of --samples² point samples", commands=("bake",), choices=INTEGRATIONS,
       pixels=True, stage="draw",
       panel={"name": "Texels", "update": False,
              "labels": {"exact": "Exact", "points": "Point Samples"},
              "item_descriptions": {"exact": "Each texel is the mean irradiance over its patch of surface, "
                                             "integrated exactly (box filter; energy conserving, steady at foci)",
                                    "points": "Each texel is the mean of N×N point samples"},
              "description": "How a baked texel's value is computed"}),
    _f("samples", "int", 1, "average N×N sample points per texel (with --integration points); default 1",
       commands=("bake",), metavar="N", low=1, high=MAX_SAMPLES, pixels=True, stage="draw",
       panel={"name": "Samples", "update": False,
              "description": "With point sampling: average N×N points per baked texel (N² times the work)"}),
    _f("previews", "bool", True, "", commands=("bake",), flag=None, off_flag="--no-previews", pixels=True,
       stage="output"),
    _f("volume", "bool", False, "also write each frame's light in the water as an OpenVDB file (volume/FFFF.vdb: "
       "grids fluence, W/m², and scatter = σ_s·fluence/4π) for Cycles/EEVEE; `link` adds it as a Volume object",
       commands=("bake",), stage="output"),
    _f("volume_voxel", "float", DEFAULT_VOXEL, f"voxel size of --volume in metres (default {DEFAULT_VOXEL:g})",
       commands=("bake",), metavar="M", label="volume voxel", low=1e-3, high=100.0, stage="output"),
    _f("projector", "bool", False, "light the receivers without a UV map through a projector map (one horizontal "
       "caustic map at their depth; `link` projects it in their materials)", commands=("bake",), pixels=True,
       stage="roles"),
    _f("half", "bool", False, "half-float EXRs (values beyond ±65504 clipped, counted)", commands=("bake",),
       pixels=True, stage="output"),
    _f("png16", "bool", False, "16-bit linear PNGs (counts × the scale in bake.json = W/m²) instead of 8-bit "
       "previews", commands=("bake",), pixels=True, stage="output"),
    _f("resume", "bool", False, "skip frames whose files are complete and were made from the same scene and "
       "settings", commands=("bake",), stage="job"),
    _f("keep_going", "bool", True, "record a failed frame and go on (the default; exit code 3 if any failed)",
       commands=("bake",), off_flag="--stop-on-error", stage="job"),
    _f("workers", "int", 1, "split the frames over N Blender processes on this machine", commands=("bake",),
       metavar="N", low=1, high=MAX_WORKERS, stage="job", worker=False),
    _f("chunk_report", "bool", False, "write this run's report under DIR/.caustic_volumes/workers/ instead of "
       "DIR/bake.json: one chunk of a farm job (a final bake of all frames with --resume merges them)",
       commands=("bake",), stage="job", worker=False),
    # render
    _f("camera", "str", REQUIRED, "the camera to render", commands=("render",), metavar="NAME", stage="render"),
    _f("frame", "int", REQUIRED, "the frame to render", commands=("render",), metavar="F", stage="render"),
    _f("out", "str", REQUIRED, "the OpenEXR file to write", commands=("render",), metavar="FILE.exr",
       stage="output"),
    _f("render_pass", "choice", "irradiance", "irradiance (W/m²), shaded (R·(K_a + E)/π through the water, plus "
       "its light shafts) or shafts (the in-scattered radiance alone, W·m⁻²·sr⁻¹)", commands=("render",),
       flag="--pass", choices=PASSES, label="pass", stage="render"),
    _f("width", "int", None, "image width in pixels (default: the scene's render size)", commands=("render",),
       metavar="W", low=1, high=MAX_TEXTURE_SIZE, allow_none=True, stage="render"),
    _f("height", "int", None, "image height in pixels (default: the scene's render size)", commands=("render",),
       metavar="H", low=1, high=MAX_TEXTURE_SIZE, allow_none=True, stage="render"),
    _f("ambient", "float", 0.0, "ambient irradiance K_a in W/m² for the shaded pass", commands=("render",),
       metavar="K_A", label="ambient irradiance K_a", low=0.0, high=MAX_AMBIENT, stage="render",
       panel={"name": "Ambient K_a", "soft_max": 10.0, "precision": 3, "update": False,
              "description": "Ambient irradiance K_a in W/m² of the lighting model R·(K_a + E), for snapshots "
                             "and renders (in the viewport, Blender's own shading plays this part)"}),
    _f("culling", "choice", "hierarchical", "", commands=("render",), flag=None, off_flag="--no-hierarchy",
       choices=CULLING, stage="render"),
    # report
    Field("out_dir", "str", REQUIRED, "the folder the report writes into", commands=("report",), flag="--out",
          metavar="DIR", stage="output"),
    Field("frame", "int", None, "the frame to measure (default: the scene's current)", commands=("report",),
          flag="--frame", metavar="F", allow_none=True, stage="report"),
    _f("budget", "float", 600.0, "wall-clock seconds for the whole report (default 600)", commands=("report",),
       metavar="SECONDS", stage="report"),
    Field("resolution", "int", 128, "texels a side (default 128)", commands=("report",), flag="--resolution",
          metavar="PX", low=4, high=MAX_TEXTURE_SIZE, stage="report"),
    _f("noise", "float", 0.01, "the reference's target noise, rel-L1 at the texels (default 0.01)",
       commands=("report",), metavar="REL_L1", stage="report"),
    Field("backend", "choice", "auto", "auto/gpu: CPU settings plus GPU ones where the GPU draws; cpu: CPU only",
          commands=("report",), flag="--backend", choices=BACKENDS, stage="report"),
    _f("cycles", "choice", "auto", "Cycles beside it: auto (MNEE shadow caustics where they can run, else path "
       "tracing)", commands=("report",), choices=CYCLES_CHOICES, stage="report"),
    _f("reference_surface", "choice", "flat", "the water the reference traces: flat triangles with interpolated "
       "normals (as Blender renders the mesh; default) or the smooth PN surface through them",
       commands=("report",), choices=REFERENCE_SURFACES, label="reference surface", stage="report"),
)


def fields_of(command):
    """The rows ``command`` takes, in table order (``scene``: the rows every command shares)."""
    if command == "scene":
        return tuple(f for f in FIELDS if set(COMMANDS) <= set(f.commands))
    return tuple(f for f in FIELDS if command in f.commands)


def pixel_fields(command="bake"):
    """Names of the settings that change a frame's pixels (the fingerprint's keys)."""
    return tuple(f.name for f in fields_of(command) if f.pixels)


def settings_class(name, command, doc, namespace=None):
    """A keyword-only dataclass with ``command``'s rows as fields (required ones first)."""
    specs = []
    for row in fields_of(command):
        if row.default is REQUIRED:
            specs.append((row.name, object))
        elif isinstance(row.default, (list, dict, set)):
            specs.append((row.name, object, field(default_factory=lambda d=row.default: type(d)(d))))
        else:
            specs.append((row.name, object, field(default=row.default)))
    cls = make_dataclass(name, specs, kw_only=True, namespace=namespace or {})
    cls.__doc__ = doc
    cls.command = command
    return cls


# ------------------------------------------------------------------------------------------
# Checks


def _is_number(value):
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def check_field(row, value):
    """Raise ``CausticInputError`` (one line, naming the setting) unless ``value`` suits ``row``."""
    if value is None and row.allow_none:
        return
    what = row.what
    if row.kind == "choice":
        if value not in row.choices:
            raise CausticInputError(f"{what} must be one of {', '.join(row.choices)}, got {value!r}")
    elif row.kind == "force":
        unknown = set(value) - set(FORCEABLE)
        if unknown:
            raise CausticInputError(f"cannot force {', '.join(sorted(unknown))}: choose from {', '.join(FORCEABLE)}")
    elif row.kind in ("int", "refine"):
        if not (isinstance(value, int) and not isinstance(value, bool)) or not _within(row, value):
            raise CausticInputError(f"{what} must be a whole number {_range_text(row)}, got {value}")
    elif row.kind == "float":
        if not (_is_number(value) and math.isfinite(value) and _within(row, value)):
            raise CausticInputError(f"{what} must be a finite number {_range_text(row)}, got {value}")
    elif row.kind == "bool":
        if not isinstance(value, bool):
            raise CausticInputError(f"{what} must be true or false, got {value!r}")
    elif row.kind == "rgb":
        if not (isinstance(value, (list, tuple)) and len(value) in (1, 3)
                and all(_is_number(v) and math.isfinite(v) and v >= 0.0 for v in value)):
            raise CausticInputError(f"{what} must be one or three finite numbers ≥ 0 (1/m), got {value!r}")
    elif row.kind == "names":
        if not (isinstance(value, (list, tuple)) and all(isinstance(n, str) and n for n in value)):
            raise CausticInputError(f"{what} must be a list of object names, got {value!r}")
    elif row.kind == "str" and not isinstance(value, str):
        raise CausticInputError(f"{what} must be text, got {value!r}")


def _within(row, value):
    return (row.low is None or value >= row.low) and (row.high is None or value <= row.high)


def _range_text(row):
    if row.low is not None and row.high is not None:
        return f"{row.low:g}–{row.high:g}"
    if row.low is not None:
        return f"≥ {row.low:g}"
    if row.high is not None:
        return f"≤ {row.high:g}"
    return ""


def check_fields(settings, skip=()):
    """Check every row of the settings' command (``skip``: names checked elsewhere, with their own words)."""
    for row in fields_of(settings.command):
        if row.name not in skip and hasattr(settings, row.name):
            check_field(row, getattr(settings, row.name))


# ------------------------------------------------------------------------------------------
# The command line


class _Names(argparse.Action):
    def __call__(self, parser, namespace, values, option_string=None):
        setattr(namespace, self.dest, [n for n in values.split(",") if n])


def _refine_arg(text):
    if text == "auto":
        return "auto"
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"refine must be a whole number K or 'auto', got {text!r}") from None


def _force_arg(text):
    try:
        return tuple(sorted(parse_force(text)))
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def _frames_arg(text):
    if not is_frame_spec(text):
        raise argparse.ArgumentTypeError(f"frames must look like 1-250, 7 or 1,5,10-20, got {text!r}")
    return text


def _rgb_arg(text):
    try:
        return tuple(float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected one number or R,G,B, got {text!r}") from None


def _path_arg(text):
    if not text.strip():
        raise argparse.ArgumentTypeError("must name a path, not an empty string")
    return text


_TYPES = {"int": int, "float": float, "refine": _refine_arg, "force": _force_arg, "frames": _frames_arg,
          "rgb": _rgb_arg}


def add_arguments(parser, command):
    """Add ``command``'s rows to an ``argparse`` parser (every flag with its help line)."""
    for row in fields_of(command):
        if row.flag is None and row.off_flag is None:
            continue
        required = row.default is REQUIRED
        default = None if required else row.default
        if row.kind == "bool" or (row.off_flag and row.kind == "choice"):
            if row.flag:
                parser.add_argument(row.flag, dest=row.name, action="store_true", default=default, help=row.help)
            if not row.off_flag:
                continue
            off_value = False if row.kind == "bool" else row.choices[1]
            off_help = (f"the opposite of {row.flag}" if row.flag else
                        _OFF_HELP.get(row.name, f"switch {row.what} off"))
            parser.add_argument(row.off_flag, dest=row.name, action="store_const", const=off_value,
                                default=default, help=off_help)
            continue
        options = {"dest": row.name, "default": default, "help": row.help, "metavar": row.metavar}
        if required:
            options["required"] = True
        if row.kind == "choice":
            options["choices"] = row.choices
            options.pop("metavar")
        elif row.kind == "names":
            options["action"] = _Names
        elif row.kind in _TYPES:
            options["type"] = _TYPES[row.kind]
        elif row.name in ("out_dir", "out"):
            options["type"] = _path_arg
        parser.add_argument(row.flag, **options)


_OFF_HELP = {
    "keep_going": "stop at the first failed frame (exit code 1)",
    "shadows": "no shadows from occluders above the water or objects under it",
    "previews": "skip the PNG previews beside the EXR files",
    "reflections": "no reflected caustics: meshes above the water are occluders, not receivers",
    "culling": "cull and clamp every beam on its own (the flat reference) instead of by parent beams",
}


def values_from_args(args, command):
    """{name: value} of ``command``'s rows from parsed arguments, normalised: ``--refine auto`` is
    K = ``ADAPTIVE_REFINE_K`` with adaptive refinement, ``--frames`` with ``--step`` the frame
    tuple (``settings.parse_frame_spec``). Raises ``CausticInputError`` for a bad frame spec."""
    values = {row.name: getattr(args, row.name) for row in fields_of(command) if hasattr(args, row.name)}
    if values.get("refine") == "auto":
        values["refine"], values["refine_adaptive"] = ADAPTIVE_REFINE_K, True
    if "frames" in values:
        values["frames"] = parse_frame_spec(values["frames"], values.pop("step", 1))
    values.pop("step", None)
    return values


def to_argv(settings, skip=()):
    """The command-line flags that give ``settings`` back (``add_arguments`` then
    ``values_from_args`` of them equals it): every row that is passed to workers and differs from
    its default, plus every required one. ``skip``: names left out (the caller adds them)."""
    argv = []
    for row in fields_of(settings.command):
        if not row.worker or row.name in skip or (row.flag is None and row.off_flag is None):
            continue
        value = getattr(settings, row.name)
        if row.default is not REQUIRED and value == row.default:
            continue
        if row.kind == "bool" or (row.off_flag and row.kind == "choice"):
            argv.append(row.flag if value is True or (row.kind == "choice" and value == row.default)
                        else row.off_flag)
        elif row.kind == "names":
            argv += [row.flag, ",".join(value)]
        elif row.kind == "frames":
            argv += [row.flag, frame_spec(value)]
        elif row.kind == "force":
            argv += [row.flag, ",".join(value)]
        elif row.kind == "rgb":
            argv += [row.flag, ",".join(repr(float(v)) for v in value)]
        elif row.kind == "float":
            argv += [row.flag, repr(float(value))]
        else:
            argv += [row.flag, str(value)]
    return argv
