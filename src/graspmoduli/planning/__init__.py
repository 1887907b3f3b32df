"""Planning: grasp transfer along shape paths (contact level so far)."""

from graspmoduli.planning.contact_transfer import ContactStep, project_to_surface, transfer_contacts, volume_centroid

__all__ = ["ContactStep", "project_to_surface", "transfer_contacts", "volume_centroid"]
