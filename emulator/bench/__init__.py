"""``emulator bench``: the performance figures, measured side by side in one run.

Ratios, not absolute times, are what the project promises: both sides of each
ratio run in the same process, interleaved, on the same inputs, so a noisy
shared machine slows both alike. Each figure is the median over repeats.
The bench lives in the emulator (it renders frames and flies fast-mode
landings), so the vehicle packages never import it.

``command`` is the CLI, ``report`` gathers the figures and prints them; one
module per stage measured (``sdre_bench``, ``vision_bench``, ``fast_mode_bench``).
"""
