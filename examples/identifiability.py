"""The identifiable parameters of three mechanisms: the analytic count against a numerical rank.

Run: ``.venv/bin/python examples/identifiability.py``. For each mechanism it builds the complete
error model (a 6-D twist per joint placement), derives the minimal identifiable set analytically,
and checks it against the numerical rank of the identification Jacobian stacked over random
assembled poses. The two agree on these mechanisms; a disagreement is printed, never hidden.
"""

from __future__ import annotations

import prru_pin as pp

MECHANISMS = ("3-PRRU", "3-PRS", "UR5")
POSES = 40  # random assembled configurations of the rank study


def main() -> None:
    """Print one line per mechanism: full parameters, analytic count, numerical rank."""
    for name in MECHANISMS:
        clm = pp.load_mechanism(name)
        em = pp.build_error_model(clm)
        minimal = pp.minimal_parameters(em)
        samples = pp.sample_workspace(clm, POSES, seed=0)
        study = pp.rank_study(em, samples.q, minimal)
        verdict = "agree" if study.numeric_rank == minimal.n else "DISAGREE"
        print(
            f"{name:8s} {em.n:4d} error parameters, analytic {minimal.n:3d},"
            f" numeric {study.numeric_rank:3d}: {verdict}"
        )


if __name__ == "__main__":
    main()
