"""What a run leaves: observers of its rows, the results folder, metrics and plots.

- :mod:`.observers` - the CSV writer, the memory recorder, the plot buffer;
- :mod:`.analyses` - the metrics and plots installed packages add (entry points);
- :mod:`.metrics` - values as ``metrics.json`` holds them;
- :mod:`.plots` - the generic plot of every recorded output;
- :mod:`.outdir` - output folders: safe names, one run per folder, atomic writes.
"""
