"""What the data hands the models: the goal paths' frame (:mod:`.goal_frame`), the leader on
each path (:mod:`.leader`) and the reasons a fallback predictor serves an actor
(:mod:`.fallback`). The sample builder writes them, the nets and the LightningModule read them;
they sit below both layers, so that neither reads the other's internals."""
