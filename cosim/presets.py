"""Named presets a scenario may refer to instead of spelling the values out.

``ENVELOPES`` maps a name to the bounds of an envelope check (``[[check]]
kind = "envelope"`` with ``preset = "<name>"``), as transfer-function tables in the
forms of ``model.tf_forms``; keys ``lower``/``upper`` given in the check itself take
precedence over the preset's. The values are data here because the generic master
knows nothing of the packages that designed them; a test holds each preset equal to
its source.
"""
from __future__ import annotations

__all__ = ["ENVELOPES"]

#: Envelope bounds by name: {"lower": table, "upper": table, "source": text}.
ENVELOPES: dict[str, dict] = {
    "qft_eq25": {
        "source": "Eq 25 of Ren et al. 2022, controllers.designs.T_L and T_U",
        "lower": {"form": "corner", "gain": 1.0, "zeros": [], "poles": [0.5, 1.0, 5.0, 30.0, 200.0, 200.0]},
        "upper": {"form": "corner", "gain": 1.0, "zeros": [0.55], "poles": [0.9, 1.0, 1.0]},
    },
}
