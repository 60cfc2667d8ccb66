"""End-to-end runs: the studies, the orthofric command, accuracy against references."""
