"""``drsc reproduce``: the paper's cases and report, and the trade study with the section beyond the paper.

    paper  the paper's runs (CASES), its figures 3-15, the targets and report.md; ``reproduce`` writes it all
    trade  every controller's tuned Pareto fronts on path1 and path2 (fig16) and beyond the paper (fig17)

Not RT-safe. Above drsc_rt.study (the tuner) and drsc_rt.output (files, figures).
"""
