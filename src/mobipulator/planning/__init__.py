"""Planners (search, seed policy), the Reeds-Shepp space and the checks they share."""
