"""Plants the controller runs against: the reduced-order LIPM (``lipm``)."""
