"""The learned pairing model's file: JSON (never pickle), checked against this code's layout."""

from __future__ import annotations

import json
from pathlib import Path

from daemon.perception.pairing.matching import COST_POWER
from daemon.perception.pairing.signature import CUES, SIGNATURE_VERSION

def _default_model_path() -> Path:
    return Path(__file__).resolve().parents[2] / "models" / "pairing.json"


def load_pairing_model(path: str | Path | None = None) -> dict:
    """Learned pairing parameters from JSON (None: the shipped ``daemon/models/pairing.json``):
    ``cue_weights`` (logit units per chi2), ``confidence_intercept``, ``stray_cost``, and how they
    were learned. A model of another signature version raises ValueError."""
    p = Path(path) if path is not None else _default_model_path()
    try:
        model = json.loads(p.read_text())
    except FileNotFoundError:
        raise FileNotFoundError(f"pairing model {p} not found; run `sockd bench --only pairing` "
                                "to learn it") from None
    for key in ("cue_weights", "stray_cost"):
        if key not in model:
            raise ValueError(f"pairing model {p} lacks {key!r}")
    version = model.get("signature_version", 1)
    power = model.get("cost_power", 1.0)
    if power != COST_POWER:
        raise ValueError(f"pairing model {p} was calibrated for the cost chi2 ** {power}, this "
                         f"sockd matches on chi2 ** {COST_POWER} (COST_POWER); rerun `sockd bench "
                         "--only pairing` to learn it again")
    if version != SIGNATURE_VERSION:
        raise ValueError(f"pairing model {p} was learned for signature version {version}, this "
                         f"sockd computes version {SIGNATURE_VERSION} (layout {list(CUES)}); "
                         "rerun `sockd bench --only pairing` to learn it again")
    unknown = set(model["cue_weights"]) - set(CUES)
    if unknown:
        raise ValueError(f"pairing model {p} weighs unknown cues {sorted(unknown)}")
    return model


def save_pairing_model(path: str | Path, model: dict) -> None:
    """Write learned pairing parameters as JSON."""
    Path(path).write_text(json.dumps(model, indent=2, sort_keys=True) + "\n")
