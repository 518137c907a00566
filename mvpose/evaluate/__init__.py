"""Evaluation (§4): the pose error of eq. 7 against ground truth, tables, plots and reports."""
