"""Motion-capture reference: BVH clips read, mapped and retargeted onto the avatar's joint angles."""
