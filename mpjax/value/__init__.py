"""Value-based batch reinforcement learning: fitted Q-iteration (:mod:`.fqi`), LAWER (:mod:`.lawer`)
and the cross-entropy FQI baselines of thesis Ch. 4 (:mod:`.ce_fqi`)."""
