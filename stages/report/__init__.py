"""``motionpipe report -o DIR``: a static HTML report of a workspace (docs/report.md).

``collect`` gathers the numbers from the manifest and the stage outputs, ``lineage`` follows one
clip from its source file to its shards, ``plots`` draws the figures (matplotlib, deterministic
SVG/PNG), ``html`` writes the page and ``browser`` drives headless Chromium over the DevTools
protocol (console errors, image loading, screenshot).
"""
