"""The ALPS MD-5000/5500 thermal transfer printer: raster language, USB packet link, simulator."""
