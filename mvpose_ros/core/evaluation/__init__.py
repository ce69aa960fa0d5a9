"""Scores and reports: metrics (MPJPE, JDR), methods run over frames, label-free quality, report files."""
