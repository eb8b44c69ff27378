"""Example scripts and small reproductions that accompany the documentation."""
