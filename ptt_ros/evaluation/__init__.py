"""Scoring registration: pairwise metrics (pairwise), trajectory metrics (odometry), inputs (sources), frame
chains (pairs), methods (methods), the eval run (runner), outputs (report, plots, trajectory)."""
