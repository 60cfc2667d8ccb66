"""Hertz line contact (Johnson, Contact Mechanics, 1985, §4.2) and the Cattaneo–Mindlin
tangential load (§7.1): a cylinder on a block as a one-element-thick slice, with the closed
forms it is checked against."""
