"""Control: allocation and the feedback law."""
