"""``crane-gateway evaluate``: the statics of one configuration."""

from __future__ import annotations

import argparse
import json
import math

from gateway.crane.joints import JOINTS, Joints, to_si
from gateway.crane.params import MAX_ELEMENT_KG, load_params
from gateway.crane.stability import AXES, CraneModel
from gateway.errors import ConfigError

HELP = "one crane configuration: CoG, reactions, tip-over moments, Wb"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--joints",
        required=True,
        metavar="SLEW,INNER,OUTER,TELESCOPE",
        help="slew, inner and outer arm angles in deg, telescope extension in m "
        "(a negative first value needs no '=': --joints -10,112,139.8,2.4)",
    )
    parser.add_argument(
        "--payload", type=float, metavar="KG", help="cargo mass (default: the parameter file's)"
    )
    parser.add_argument("--config", metavar="F", help="crane parameter file (TOML)")
    parser.add_argument("--json", action="store_true", help="one JSON object on stdout")


def parse_joints(text: str, params) -> Joints:
    """'135,112,139.8,2.4' -> Joints in SI, each checked against the crane's range."""
    parts = text.split(",")
    if len(parts) != 4:
        raise ConfigError("--joints", "", f"needs 4 comma-separated values, got {text!r}")
    values = []
    for name, part in zip(JOINTS, parts, strict=True):
        try:
            si = to_si(name, float(part))
        except ValueError:
            raise ConfigError("--joints", name, f"not a number: {part!r}") from None
        rng = params.joint_ranges[name]
        problem = rng.problem(name, si)
        if problem is not None:
            raise ConfigError("--joints", name, problem)
        values.append(si % (2 * math.pi) if rng.wraps else si)
    return Joints(*values)


def tipping(st) -> dict:
    """Whether the configuration stands, in words and as data: ``state`` is "stable",
    "below_stop_bound" (Wb < 0 with all four supports down), "support_lifted" (standing on
    three) or "tips_over" (the system CoG outside the support contour)."""
    lifted = [f"S{i + 1}" for i, r in enumerate(st.reactions_n) if r <= 0.0]
    axis = AXES[st.governing_axis]
    outside = -min(st.axis_distance_m)
    supports = ", ".join(lifted)
    lifted_words = f"support{'s' if len(lifted) > 1 else ''} {supports} lifted"
    if outside > 0.0:
        state = "tips_over"
        text = f"TIPS OVER about {axis}: " + (f"{lifted_words}, " if lifted else "")
        text += f"CoG {outside:.2f} m outside the contour"
    elif lifted:
        state = "support_lifted"
        text = (
            f"UNSAFE: {lifted_words}, standing on {4 - len(lifted)}; CoG {-outside:.2f} m "
            f"inside {axis}"
        )
    elif st.wb < 0.0:
        state = "below_stop_bound"
        text = f"UNSAFE: Wb {st.wb:.4f} below the stop bound 0 (governing axis {axis})"
    else:
        state = "stable"
        text = f"stable: CoG {-outside:.2f} m inside {axis}, the nearest tip-over axis"
    return {
        "state": state,
        "text": text,
        "axis": axis,
        "lifted_supports": lifted,
        "cog_outside_m": outside if outside > 0.0 else None,
    }


def run(args: argparse.Namespace) -> int:
    params = load_params(args.config)
    joints = parse_joints(args.joints, params)
    payload = params.payload_kg if args.payload is None else args.payload
    if not 0.0 <= payload <= MAX_ELEMENT_KG:  # nan too
        raise ConfigError(
            "--payload", "", f"must be in [0, {MAX_ELEMENT_KG:g}] kg, got {args.payload}"
        )
    st = CraneModel(params).evaluate(joints, payload)
    result = {
        "wb": st.wb,
        "reactions_kn": [r / 1e3 for r in st.reactions_n],
        "dm_knm": [m / 1e3 for m in st.dm_nm],
        "governing_axis": AXES[st.governing_axis],
        "cog_m": list(st.cog_m),
        "total_weight_kn": st.total_weight_n / 1e3,
        "axis_distance_m": list(st.axis_distance_m),
        "payload_kg": payload,
        "tipping": tipping(st),
    }
    if args.json:
        print(json.dumps(result))
        return 0
    x, y, z = st.cog_m
    print(
        f"Wb = {st.wb:.4f}   governing axis {AXES[st.governing_axis]}   "
        f"Gu = {st.total_weight_n / 1e3:.2f} kN   payload {payload:.0f} kg"
    )
    print(f"system CoG  x = {x:.3f} m   y = {y:.3f} m   z = {z:.3f} m")
    print("            " + "".join(f"{name:>10s}" for name in AXES))
    print("dM   kN m   " + "".join(f"{m / 1e3:10.2f}" for m in st.dm_nm))
    print("d    m      " + "".join(f"{d:10.3f}" for d in st.axis_distance_m))
    print("            " + "".join(f"{f'S{i + 1}':>10s}" for i in range(4)))
    print("Ry   kN     " + "".join(f"{r / 1e3:10.2f}" for r in st.reactions_n))
    print(result["tipping"]["text"])
    return 0
