"""What the paper publishes, shown in report.md beside our numbers, with the budget each was measured at.

Burda et al., "Large-Scale Study of Curiosity-Driven Learning" (ICLR 2019). Transcribed from the
paper's text, its 48-game figure's caption and its sparse-reward table; the paper does not give the
per-game win/loss lists behind its percentages.
"""

from __future__ import annotations

# Share of the 48 Atari games on which the method beats a uniformly random agent. "end": the
# experiments section's text ("collects more game reward than a random agent"); "most": the
# 48-game figure's caption ("for the majority of the training process").
WIN_RATES = {"rf": {"end": 0.70, "most": 0.67}, "idf": {"end": 0.75, "most": 0.71}}
WIN_RATES_BUDGET = "48 Atari games, the paper's full runs"

IDF_BETTER_THAN_RF = 0.55  # share of the 48 games (the experiments section's text)

# The sparse-reward table: mean ± standard error over 3 seeds after 100 million frames;
# extrinsic coefficient 1, intrinsic 0.01.
SPARSE = {
    "extrinsic": {"Gravitar": (999.3, 220.7), "Freeway": (33.3, 0.6), "Venture": (0.0, 0.0),
                  "PrivateEye": (5020.3, 395.0), "MontezumaRevenge": (1783.0, 691.7)},
    "ext_int": {"Gravitar": (1165.1, 53.6), "Freeway": (32.8, 0.3), "Venture": (416.0, 416.0),
                "PrivateEye": (3036.5, 952.1), "MontezumaRevenge": (2504.6, 4.6)},
}  # fmt: skip
SPARSE_BUDGET = "100 million frames, 3 seeds"
