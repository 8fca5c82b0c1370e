"""Control design and analysis: the article's QFT designs (``controllers.designs``),
discretization and difference equations (``controllers.discrete``, standard library
only), and the QFT toolkit. Nothing here knows about FMI.
"""
