"""The pages under their names and their .html names, and the API docs from local files.

The app is not started (no lifespan, so no worker): these routes serve files only."""

import re

import pytest
from fastapi.testclient import TestClient

from backend.app.main import FRONTEND_DIR, create_app
from backend.app.settings import Settings

PAGES = [
    "runs",
    "compare",
    "identification",
    "payloads",
    "design",
    "identification-result",
    "benchmark",
    "commission",
]


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    data_dir = tmp_path_factory.mktemp("pages")
    settings = Settings(database_url=f"sqlite:///{data_dir / 'flexlab.db'}", data_dir=data_dir)
    return TestClient(create_app(settings))


@pytest.mark.parametrize("name", PAGES)
def test_a_page_opens_under_its_name_and_its_html_name(client, name):
    page = (FRONTEND_DIR / f"{name}.html").read_bytes()
    for path in (f"/{name}", f"/{name}.html", f"/{name}?runs=1,2"):
        response = client.get(path)
        assert response.status_code == 200, path
        assert "text/html" in response.headers["content-type"] and response.content == page


def test_the_navigation_links_open_their_pages(client):
    header = (FRONTEND_DIR / "js" / "header.js").read_text()
    links = re.findall(r'href: "([^"]+)"', header)
    assert len(links) >= 6
    for link in links:
        response = client.get(link)
        assert response.status_code == 200 and "text/html" in response.headers["content-type"]


def test_an_unknown_name_is_still_404(client):
    assert client.get("/no-such-page").status_code == 404


@pytest.mark.parametrize("path", ["/docs", "/redoc"])
def test_the_docs_load_only_files_the_app_serves(client, path):
    html = client.get(path).text
    urls = re.findall(r'(?:src|href|spec-url)="([^"]+)"', html) + re.findall(r"url: '(.+)'", html)
    assert len(urls) >= 3 and "://" not in html
    for url in urls:
        response = client.get(url)
        assert response.status_code == 200 and len(response.content) > 1000, url
