"""Froude similarity: a laboratory model at 1:N scaled back to its prototype, and forth.

A tsunami model keeps the Froude number u / sqrt(g L) of its prototype (gravity and the water are
the same in both, the model's lengths N times smaller). Every quantity then scales by a power of
N, its length dimension with time counted as half a length (t ~ L / u ~ sqrt(L / g)) and mass as
three lengths (the same density):

    length, depth, runup       N        speed              N^(1/2)
    time                       N^(1/2)  force              N^3
    impulse (force x time)     N^(7/2)  pressure           N
    moment                     N^4      momentum flux h u^2  N^2 (m^3/s^2)
    area                       N^2      volume, mass       N^3

Viscosity and surface tension do not scale this way: a small model's boundary layers, air
entrainment and breaking are relatively stronger (the usual scale effects of a flume); the
scaled figures are what Froude similarity says, not a correction for them.

`[run] model_scale = N` says the scene is a 1:N model; `tsim analyze` then adds summary.json's
`prototype` (the headline figures scaled to the prototype) beside the model's own.
"""

from collections.abc import Mapping

# the exponent of N for each quantity: prototype = model * N ** exponent
EXPONENTS = {
    "length": 1.0,
    "time": 0.5,
    "speed": 0.5,
    "acceleration": 0.0,
    "force": 3.0,
    "impulse": 3.5,
    "pressure": 1.0,
    "moment": 4.0,
    "momentum_flux": 2.0,
    "area": 2.0,
    "volume": 3.0,
    "mass": 3.0,
}
UNITS = {
    "length": "m",
    "time": "s",
    "speed": "m/s",
    "acceleration": "m/s^2",
    "force": "N",
    "impulse": "N s",
    "pressure": "Pa",
    "moment": "N m",
    "momentum_flux": "m^3/s^2",
    "area": "m^2",
    "volume": "m^3",
    "mass": "kg",
}


def factor(quantity: str, scale: float) -> float:
    """prototype / model for `quantity` at a 1:`scale` model."""
    if quantity not in EXPONENTS:
        raise ValueError(f"unknown quantity {quantity!r}: expected one of {', '.join(EXPONENTS)}")
    if not scale > 0:
        raise ValueError(f"model scale {scale!r}: expected a positive number (1:N)")
    return float(scale) ** EXPONENTS[quantity]


def to_prototype(value: float, quantity: str, scale: float) -> float:
    """A model's `value` of `quantity` at its 1:`scale` prototype."""
    return value * factor(quantity, scale)


def to_model(value: float, quantity: str, scale: float) -> float:
    """A prototype's `value` of `quantity` in its 1:`scale` model."""
    return value / factor(quantity, scale)


# summary.json's figures and their quantities (per surface; the force history's; the hazard's)
_SURFACE = {
    "impulse_magnitude": "impulse",
    "sum_abs_impulse": "impulse",
    "peak_force": "force",
    "peak_force_time": "time",
    "first_contact_time": "time",
}
_HISTORY = {
    "peak_force": "force",
    "peak_force_time": "time",
    "peak_fluid_force": "force",
    "peak_contact_force": "force",
    "peak_horizontal_fluid_force": "force",
    "peak_moment": "moment",
}
_FILTERED = {  # force_history.filtered (analyze/load_filter.py); its cut-off scales as 1 / time
    "peak_force": "force",
    "peak_force_time": "time",
    "peak_horizontal_fluid_force": "force",
    "peak_horizontal_fluid_force_time": "time",
}
_STRUCTURE = {
    "max_depth": "length",
    "max_momentum_flux": "momentum_flux",
    "width": "length",
    "drag_force": "force",
    "bore_force": "force",
    "simulated_peak_force": "force",
}


def _scaled(d: Mapping, keys: Mapping[str, str], scale: float) -> dict:
    return {k: to_prototype(d[k], q, scale) for k, q in keys.items() if isinstance(d.get(k), (int, float))}


def prototype_summary(summary: Mapping, scale: float) -> dict:
    """summary.json's `prototype`: its headline figures scaled from the 1:`scale` model."""
    surfaces = {}
    for name, s in summary.get("surfaces", {}).items():
        entry = _scaled(s, _SURFACE, scale)
        history = s.get("force_history") or {}
        if history.get("peak_force") is not None:
            entry["force_history"] = _scaled(history, _HISTORY, scale)
            filtered = history.get("filtered")
            if isinstance(filtered, Mapping) and isinstance(filtered.get("cutoff_hz"), (int, float)):
                entry["force_history"]["filtered"] = {
                    **_scaled(filtered, _FILTERED, scale),
                    "cutoff_hz": filtered["cutoff_hz"] / factor("time", scale),
                }
        surfaces[name] = entry
    out: dict = {
        "scale": float(scale),
        "similarity": "Froude: lengths x N, times and speeds x N^0.5, forces x N^3, impulses x N^3.5",
        "factors": {q: factor(q, scale) for q in EXPONENTS},
        "units": UNITS,
        "duration": to_prototype(summary.get("duration", 0.0), "time", scale),
        "surfaces": surfaces,
    }
    hazard = summary.get("hazard")
    if hazard:
        h: dict = {
            "area": {k: to_prototype(v, "area", scale) for k, v in (hazard.get("area") or {}).items()},
            "max_depth": to_prototype(hazard["max_depth"]["value"], "length", scale),
            "max_speed": to_prototype(hazard["max_speed"]["value"], "speed", scale),
            "max_momentum_flux": to_prototype(hazard["max_momentum_flux"]["value"], "momentum_flux", scale),
            "structures": {
                n: _scaled(s, _STRUCTURE, scale) for n, s in (hazard.get("structures") or {}).items()
            },
        }
        runup = hazard.get("runup")
        if runup:
            h["runup"] = {
                "max_runup": to_prototype(runup["max_runup"], "length", scale),
                "time": to_prototype(runup["time"], "time", scale),
            }
        out["hazard"] = h
    return out
