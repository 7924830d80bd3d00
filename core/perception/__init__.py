"""Sections 4.1(a), 6.2 and 7(b): from what the camera sees to one of the 319 states; noise and delay; one make_mapper."""
