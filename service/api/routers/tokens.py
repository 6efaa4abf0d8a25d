"""API tokens (admin only): create, list, revoke."""
from __future__ import annotations

from datetime import UTC, datetime

from fastapi import APIRouter, Request, status
from sqlalchemy import select

from schemas.api import TokenCreate, TokenCreated, TokenList, TokenOut
from service.api.auth import Admin, create_token, hash_token
from service.api.deps import API_PREFIX, IdPath, SessionDep, not_found
from service.store.models import ApiToken

router = APIRouter(prefix=API_PREFIX, tags=["tokens"])


@router.post("/tokens", response_model=TokenCreated, status_code=status.HTTP_201_CREATED,
             summary="Create a token; the plaintext is in this response only")
def post_token(body: TokenCreate, session: SessionDep, _: Admin) -> TokenCreated:
    plaintext = create_token(session, body.role.value, body.name, body.expires_in_s)
    row = session.scalar(select(ApiToken).where(ApiToken.token_hash == hash_token(plaintext)))
    return TokenCreated(**TokenOut.model_validate(row).model_dump(), token=plaintext)


@router.get("/tokens", response_model=TokenList, summary="List tokens (never their plaintext)")
def list_tokens(session: SessionDep, _: Admin) -> TokenList:
    rows = session.scalars(select(ApiToken).order_by(ApiToken.id))
    return TokenList(items=[TokenOut.model_validate(r) for r in rows])


@router.delete("/tokens/{token_id}", response_model=TokenOut, summary="Revoke a token (idempotent)",
               responses={404: {"description": "no such token"}})
def revoke_token(token_id: IdPath, session: SessionDep, _: Admin, request: Request) -> TokenOut:
    row = session.get(ApiToken, token_id)
    if row is None:
        raise not_found(f"token {token_id}")
    if row.revoked_at is None:
        row.revoked_at = datetime.now(UTC)
        session.commit()
        request.app.state.notifier.notify()  # open streams of this token end now (they re-check it)
    return TokenOut.model_validate(row)
