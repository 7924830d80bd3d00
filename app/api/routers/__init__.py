"""One APIRouter per area of the API (FastAPI's bigger-applications layout)."""
