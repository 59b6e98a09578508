"""Figures (matplotlib, PNG). Nothing else imports plotting.

The package never selects a matplotlib backend: the figures are drawn with the
backend of whoever runs them (a notebook's inline backend stays in place) and
closed once written; the command line selects Agg (``supercav_casadi.cli``).
"""
