"""The counting formulas of the literature (as quoted by Kong et al. 2021, introduction),
applied to a model with its terms read from the model as written."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

from ..model import ClosedLoopModel

#: Arbitrarily located frames of the literature's formulas: the base and the measured frame.
_FRAMES = 2


@dataclass(frozen=True)
class FormulaCount:
    """One counting formula of the literature applied to a model.

    Attributes:
        name: who proposed it (``"Lin 1989"``).
        expression: the formula in its authors' terms.
        terms: the formula with this model's numbers (empty when it does not apply).
        value: its value, or None when its terms do not apply (``note`` says why).
        note: why it does not apply, or empty.
    """

    name: str
    expression: str
    terms: str
    value: int | None
    note: str = ""

    def holds(self, numeric: int) -> bool | None:
        """Whether it predicts the numerical rank (None: it does not apply)."""
        return None if self.value is None else self.value == numeric


def _limb_of_joints(clm: ClosedLoopModel) -> dict[int, int]:
    """Pinocchio joint id -> the id of its limb's root joint (a joint whose parent is the base)."""
    parents = clm.model.parents
    out = {}
    for jid in range(1, clm.model.njoints):
        root = jid
        while parents[root] != 0:
            root = parents[root]
        out[jid] = root
    return out


def _yin(clm: ClosedLoopModel) -> FormulaCount:
    """Yin's sum over limbs of ``4 r_i + 2 p_i + 6 - N_p,i - N_0,i`` (``N_0,i = 0``)."""
    limb_of = _limb_of_joints(clm)
    expression = "sum_i (4r_i+2p_i+6-Np_i-N0_i)"
    for c in clm.closures:
        ends = [clm.model.frames[f].parentJoint for f in (c.frame_a_id, c.frame_b_id)]
        if 0 not in ends and limb_of[ends[0]] == limb_of[ends[1]]:
            return FormulaCount(
                "Yin", expression, "", None, f"loop {c.name} lies inside one limb (not a chain)"
            )
    passive = {int(clm.model.getJointId(n)) for n in clm.passive_joints}
    terms: Counter[str] = Counter()  # equal limbs are written once, with their number
    total = 0
    for root in sorted(set(limb_of.values())):
        joints = [j for j, r in limb_of.items() if r == root]
        kinds = [clm.joint_kind(clm.model.names[j]) for j in joints]
        r, p = kinds.count("revolute"), kinds.count("prismatic")
        n_p = sum(j in passive for j in joints)
        terms[f"(4*{r}+2*{p}+6-{n_p}-0)"] += 1
        total += 4 * r + 2 * p + 6 - n_p
    written = "+".join(t if k == 1 else f"{k}*{t}" for t, k in terms.items())
    return FormulaCount("Yin", expression, written, total)


def literature_counts(clm: ClosedLoopModel) -> tuple[FormulaCount, ...]:
    """Lin's, Vischer's, Legnani's and Yin's counts of a model.

    The literature's formulas (as quoted by Kong et al. 2021, introduction) count joints by type;
    our models write every joint as one revolute or prismatic axis (an S is three intersecting
    revolutes, a U two, a C would be a revolute and a prismatic), so their terms are read from the
    model as written: ``R``, ``P`` every revolute and prismatic joint; ``SS``, ``C`` and ``S_I`` are
    0 (no joint of another type); ``E`` the actuated (encoder) joints; ``F`` the independent loops
    (one per closure of the spanning tree); ``L = 2`` arbitrarily located frames (the base, seen by
    the measuring device, and the measured frame). Yin's limbs are the subtrees of the base: it
    applies when every loop joins two limbs (no loop inside a limb), with ``N_0,i = 0`` (the
    screw-theory term is not derived here). Lin's formula is for a single loop (``F = 1``). Under
    this reading, Vischer's formula is Everett's ``4R + 2P + 6`` for a serial arm and Lin's for one
    loop.

    Args:
        clm: the model (joints as written).

    Returns:
        The four formulas, each with its terms and value (None where its terms do not apply).
    """
    kinds = [clm.joint_kind(n) for n in list(clm.model.names)[1:]]
    R, P = kinds.count("revolute"), kinds.count("prismatic")
    E, F = len(clm.actuated_joints), len(clm.closures)
    # SS, C, S_I: no joint of those types in a model written with one-axis joints
    ss = c = s_i = 0
    base = 3 * R + P + E + 6 * _FRAMES + 6 * (F - 1)
    lin = (
        FormulaCount(
            "Lin 1989", "3R+P+SS+E+6+6", f"3*{R}+{P}+{ss}+{E}+6+6", 3 * R + P + ss + E + 12
        )
        if F == 1
        else FormulaCount("Lin 1989", "3R+P+SS+E+6+6", "", None, f"a single loop only ({F} loops)")
    )
    vischer = FormulaCount(
        "Vischer",
        "3R+P+SS+E+6L+6(F-1)",
        f"3*{R}+{P}+{ss}+{E}+6*{_FRAMES}+6*({F}-1)",
        base + ss,
    )
    legnani = FormulaCount(
        "Legnani 2007",
        "3R+P+2C+SI+E+6L+6(F-1)",
        f"3*{R}+{P}+2*{c}+{s_i}+{E}+6*{_FRAMES}+6*({F}-1)",
        base + 2 * c + s_i,
    )
    return lin, vischer, legnani, _yin(clm)
