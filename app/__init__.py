"""FlightMargin: is there enough battery for this mission, and how much is left over?"""

__version__ = "0.1.0"
