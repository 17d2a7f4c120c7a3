"""Reports: the paper's tables (Markdown, LaTeX, CSV), seaborn figures and t-SNE from run folders."""

from concordctl.report.build import Report, build_report

__all__ = ["Report", "build_report"]
