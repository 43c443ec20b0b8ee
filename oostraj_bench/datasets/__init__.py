"""Real datasets in the common schema: Vi-Fi and JRDB raw files, and the paper's pickles.

One adapter per source (:mod:`.vifi`, :mod:`.jrdb`, :mod:`.oostraj_pkl`) parses its files into
:class:`~oostraj_bench.datasets.assemble.SceneData`, and :func:`.assemble.build_dataset` writes
every source the same way. Each import parses and checks everything before it writes, and writes
atomically: a bad file leaves nothing at ``--out``.
"""
