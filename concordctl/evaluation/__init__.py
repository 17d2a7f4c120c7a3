"""Evaluation: P_i(t) matrices, continual-coordination metrics and significance marks."""

from concordctl.evaluation.metrics import (all_metrics, as_matrix, average, forgetting, forward_transfer,
                                           max_forgetting_per_teammate, plasticity, wilcoxon_mark, wilcoxon_test)

__all__ = ["all_metrics", "as_matrix", "average", "forgetting", "forward_transfer", "max_forgetting_per_teammate",
           "plasticity", "wilcoxon_mark", "wilcoxon_test"]
