"""Plant simulation for mip_balance."""
