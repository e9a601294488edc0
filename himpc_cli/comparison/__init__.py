"""The ``compare`` stage's library: gather track runs, build the paper's tables (I, II,
the Fig. 4 comparison, V) with the published values beside ours, draw Figs. 3, 4 and 7
from the runs' MCAP logs, and write the Markdown report."""
