"""NASA-TLX in a browser: the questionnaire page, its checks and its local web server."""
