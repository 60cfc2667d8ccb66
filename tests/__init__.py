"""The test suite: its folders mirror orthofric's sub-packages (imported as tests.<folder>)."""
