"""Experiments of the paper: TOML configs, the sweep runner (local or Ray), figures, report."""
