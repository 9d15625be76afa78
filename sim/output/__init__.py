"""What a run leaves on disk: run directories, CSV/KML/JSON exports and figures (see README.md)."""
