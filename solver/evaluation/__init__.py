"""Quality measures shared by the solver and its baselines, the deformation-transfer baseline, highlights."""
