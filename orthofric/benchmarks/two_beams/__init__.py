"""The two-beam benchmark of the paper (Examples 1-4, Tables 1-2)."""
