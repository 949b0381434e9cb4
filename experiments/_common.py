"""Small helpers shared by the experiment scripts (not part of the library)."""

import csv
import os
import pathlib
import tempfile

ROOT = pathlib.Path(__file__).resolve().parent.parent
# Every number the paper reports (Khalil et al. 2018), one row each, with its figure.
MEASUREMENTS = ROOT / "data" / "paper_measurements.csv"


# Corners of the SPEC parameter box (viscosity 0.05 / 20 Pa s, frequency 0.1 / 100 Hz, Young's
# modulus 1e7 / 1e10 Pa, tail length 100 / 1000 um) along the soft-slow and stiff-fast
# diagonals, both modes, and the paper's robot: (viscosity Pa s, frequency Hz, modulus Pa,
# tail length m, mode).
BOX_CORNERS = [
    (0.05, 0.1, 1e7, 100e-6, "planar"),
    (20.0, 100.0, 1e10, 1000e-6, "helical"),
    (20.0, 0.1, 1e7, 1000e-6, "planar"),
    (0.05, 100.0, 1e10, 100e-6, "helical"),
    (1.0, 1.0, 0.58e9, 300e-6, "helical"),  # the paper's robot
]


def paper_rows(quantity=None):
    """Rows of data/paper_measurements.csv (dicts of strings), optionally of one quantity."""
    with open(MEASUREMENTS) as fh:
        return [r for r in csv.DictReader(fh) if quantity is None or r["quantity"] == quantity]


def measured_speeds(frequency=1.0):
    """{(mode, viscosity Pa s): (speed um/s, uncertainty um/s)} of the measured mean speeds."""
    return {(r["mode"], float(r["viscosity_Pa_s"])): (float(r["value"]), float(r["uncertainty"]))
            for r in paper_rows("mean_speed") if float(r["frequency_Hz"]) == frequency}


def atomic_write(path, data, mode="w"):
    """Write `data` to `path` through a temporary file and a rename: an interrupted run never
    leaves a half-written result."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, mode) as fh:
            fh.write(data)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp creates 0600; give the usual permissions
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def paper_value(quantity, mode, viscosity=None):
    """The value (a string, as printed) of the paper's `quantity` for `mode` (and viscosity)."""
    for r in paper_rows(quantity):
        if r["mode"] == mode and (viscosity is None or float(r["viscosity_Pa_s"]) == viscosity):
            return r["value"]
    return ""


def crossover(freqs, helical, planar):
    """The frequency (linear interpolation) where helical stops beating planar; None if never."""
    d = [h - p for h, p in zip(helical, planar, strict=True)]
    for i in range(len(d) - 1):
        if d[i] > 0 >= d[i + 1]:
            return float(freqs[i] + (freqs[i + 1] - freqs[i]) * d[i] / (d[i] - d[i + 1]))
    return None


def add_model_arguments(ap):
    """`--tail-model` and `--hydrodynamics` (SimConfig.tail_model / .hydrodynamics) on an
    argparse parser; `model_arguments` reads them."""
    ap.add_argument("--tail-model", choices=("small_deflection", "rod"),
                    default="small_deflection",
                    help="tail model (SimConfig.tail_model); 'rod' adds _rod to the outputs")
    ap.add_argument("--hydrodynamics", choices=("rft", "nonlocal"), default="rft",
                    help="SimConfig.hydrodynamics; 'nonlocal' adds _nonlocal to the outputs")


def model_arguments(args, stem):
    """(SimConfig keywords, output stem, command-line suffix) of `add_model_arguments`' options:
    `stem`, then _rod for the rod, then _nonlocal for nonlocal hydrodynamics."""
    rod, nonlocal_ = args.tail_model == "rod", args.hydrodynamics == "nonlocal"
    suffix = (" --tail-model rod" if rod else "") + (" --hydrodynamics nonlocal" if nonlocal_
                                                      else "")
    return (dict(tail_model=args.tail_model, hydrodynamics=args.hydrodynamics),
            stem + ("_rod" if rod else "") + ("_nonlocal" if nonlocal_ else ""), suffix)
