"""Scenario runs: in-process simulation of a cell, recording, report and figures."""
