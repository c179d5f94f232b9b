"""Scoring registration: pairwise metrics (pairwise), trajectory metrics (odometry), inputs (sources), frame
chains (pairs), methods (methods, ptt_method), the eval run (runner), outputs (report, plots, trajectory)."""
