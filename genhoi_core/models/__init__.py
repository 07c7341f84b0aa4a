"""The two GenHOI networks: Object-AnchorNet (stage 1) and ContactDM (stage 2)."""
