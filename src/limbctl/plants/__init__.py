"""Plants: static model descriptions, apart from the state they are evaluated at."""
