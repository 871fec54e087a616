"""Reports for a run directory: the fitness-per-generation plot and a self-contained report.html."""

from forge.report.html import build_report
from forge.report.plots import fitness_plot_png, fitness_series, write_fitness_plot

__all__ = ["build_report", "fitness_plot_png", "fitness_series", "write_fitness_plot"]
