"""Ground truth, projects, matching, metrics and file formats (chapter 4). Headless: no Qt."""
