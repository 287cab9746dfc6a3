"""flexlab backend: the web application, its storage and the pure numerical packages."""
