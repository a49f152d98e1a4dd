"""The paper reproduction (``python -m studies.paper.reproduce``)."""
