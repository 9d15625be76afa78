"""formflight simulator: scenarios, vehicle models, the run loop, results and the CLI."""
