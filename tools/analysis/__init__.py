"""Analysis of runs and logs: KPIs, reports, inspection of CAN logs, CAN timing, plots, tables."""
