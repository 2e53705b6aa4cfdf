"""Part II: feedback records, the simulated rater, the feedback log and the rating widget."""
