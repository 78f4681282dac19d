-- An account whose password someone else set (an admin, the demo) must choose its own at first
-- sign-in: until then every request but /api/auth/me, /password and /logout is refused.
ALTER TABLE accounts ADD COLUMN must_change_password INTEGER NOT NULL DEFAULT 0;
