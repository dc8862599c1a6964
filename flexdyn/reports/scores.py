"""One number per comparison entry (FORMULATION.md section 6), below ``compare`` (which
builds the entries) and ``sweep`` (which ranks them): no model registry, no run here."""

from __future__ import annotations

AXIAL = "u1"


def kind(component: str) -> str:
    """``axial`` for u1 (along the panel's length), ``transverse`` for u2 and u3."""
    return "axial" if component == AXIAL else "transverse"


def represents_kind(axial_shortening: bool, component: str) -> bool:
    """Whether a model (with or without the axial shortening) represents a component."""
    return axial_shortening or kind(component) != "axial"


def main_component_error(entry: dict) -> float | None:
    """Largest relative L2 error over the moving monitors' dominant components (each
    judged on its own panel, ``compare.monitor_verdicts``), or None."""
    rel = [v["rel_l2"] for v in entry.get("monitors", {}).values()
           if v["status"] == "ok" and v.get("rel_l2") is not None]
    return max(rel, default=None)


def worst_component_error(entry: dict) -> float | None:
    """Largest relative L2 error over every represented component of a moving monitor
    that is not ~1000 times smaller than that monitor's dominant one (an entry's
    ``axial_shortening``: whether its model represents u1; True when absent)."""
    axial = entry.get("axial_shortening", True)
    worst = []
    for key, v in entry.get("monitors", {}).items():
        if v["status"] != "ok":
            continue
        top = entry["errors"][f"{key}.{v['component']}"]["ref_norm"]
        worst += [e["rel_l2"] for name, e in entry["errors"].items()
                  if name.rsplit(".", 1)[0] == key and e["rel_l2"] is not None
                  and represents_kind(axial, name.rsplit(".", 1)[1])
                  and e["ref_norm"] >= 1e-3 * top]
    return max(worst, default=None)
