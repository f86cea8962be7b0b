"""From MLflow runs to the paper's tables and figures: load (runs, curves), stats, tables, figures, report."""
