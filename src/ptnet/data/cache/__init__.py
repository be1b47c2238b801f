"""The sample cache: sharded, resumable preprocessing that concurrent builders share, and a
memory-mapped store that loads without unpickling.

A source lists its records (files, logs, scenes: units that load independently). The records
are cut into shards of ``records_per_shard``. A builder claims a shard (an exclusive-create
claim file, kept fresh by a heartbeat), builds it in a worker process and writes it as a folder
that appears by one rename; so builders started together (sweep jobs, DDP ranks, array tasks,
``python -m ptnet.tasks.preprocess``) split the shards, an interrupted build resumes with the
missing ones, and the claim of a builder that stopped (its process is gone, or its heartbeat is
older than :data:`~.claims.STALE_SECONDS`) is taken over. Correctness never rests on the claims:
shards are deterministic and written atomically, so a shard built twice (a lost race) is only work
repeated. When every shard exists, one builder (holding the ``merge`` claim) concatenates them
into one ``.npy`` file per field, float64 fields in float32 except
:data:`~ptnet.data.samples.store.FLOAT64_KEYS`, and the shards are deleted.

The merged store is read with ``np.load(mmap_mode=...)`` and JSON: no pickle runs, the samples
stay on disk and in the page cache (shared by every process that reads them), and a split or a
training fraction touches only its own rows. Every file's size and BLAKE2 checksum are recorded
at writing. Verification (:data:`~.layout.VERIFY_LEVELS`): every load makes the cheap checks
(the JSON files parse, every recorded file exists with its recorded size, each ``.npy`` header
parses and its shape and dtype fill exactly the file, the rows agree with ``meta.json``); every
checksum is checked where it matters: by the merge (it reads back what it wrote, before the
cache is marked complete), at the first load after this machine restarted (every file appears by
rename, so a process that crashed leaves no half file; a machine that crashed may have lost
written pages that the rename made visible), and on request (``verify="full"``,
``data.cache_verify``). A file that fails raises :class:`~.layout.CacheDamaged` naming it; a
cache written by another layout (format or sample fields) raises
:class:`~.layout.CacheOutdated`; the DataModule rebuilds either with one warning.

Layout of a cache folder::

    <cache_dir>/<source name>-<hash>/index.json      format, source, shard plan, complete
                                    /listing.json    size and mtime of every dataset file
                                    /claims/00000    who builds shard 0 (JSON), heartbeat mtime
                                    /shards/00000/   a built shard: <field>.npy, meta.json
                                    /samples/        the merged store: <field>.npy, meta.json
                                    /summary.txt

The parts: :mod:`.layout` (format, file names, errors, atomic writes, checksums), :mod:`.folder`
(the index: shard plan and listing of the dataset files), :mod:`.claims` (builders sharing the
shards), :mod:`.build` (building the shards), :mod:`.merge` (the store from the shards),
:mod:`.checks` (verification) and :mod:`.load` (the memory-mapped store).
"""
