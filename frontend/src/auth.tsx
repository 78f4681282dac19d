// Who is signed in. The session itself is an HttpOnly cookie; the console only keeps the user and
// the CSRF token that state-changing requests must carry.
import { createContext, useCallback, useContext, useEffect, useState, type ReactNode } from "react";
import { api, call, setCsrfToken, setUnauthorizedHandler } from "./api/client";
import type { User } from "./api/types";

interface AuthState {
  user: User | null;
  checking: boolean;
  signIn: (username: string, password: string) => Promise<void>;
  signOut: () => Promise<void>;
  changePassword: (currentPassword: string, newPassword: string) => Promise<void>;
}

const AuthContext = createContext<AuthState | null>(null);

export function AuthProvider(props: { children: ReactNode }) {
  const [user, setUser] = useState<User | null>(null);
  const [checking, setChecking] = useState(true);

  useEffect(() => {
    setUnauthorizedHandler(() => {
      setCsrfToken("");
      setUser(null);
    });
    api
      .GET("/api/auth/me")
      .then(({ data, response }) => {
        if (response.ok && data) {
          setCsrfToken(data.csrf_token);
          setUser(data.user);
        }
      })
      .catch(() => {})
      .finally(() => setChecking(false));
  }, []);

  const signIn = useCallback(async (username: string, password: string) => {
    const data = await call(api.POST("/api/auth/login", { body: { username, password } }));
    setCsrfToken(data.csrf_token);
    setUser(data.user);
  }, []);

  const changePassword = useCallback(async (currentPassword: string, newPassword: string) => {
    const data = await call(
      api.POST("/api/auth/password", { body: { current_password: currentPassword, new_password: newPassword } }),
    );
    setUser(data.user);
  }, []);

  const signOut = useCallback(async () => {
    try {
      await api.POST("/api/auth/logout");
    } finally {
      setCsrfToken("");
      setUser(null);
    }
  }, []);

  return <AuthContext.Provider value={{ user, checking, signIn, signOut, changePassword }}>{props.children}</AuthContext.Provider>;
}

export function useAuth(): AuthState {
  const ctx = useContext(AuthContext);
  if (!ctx) throw new Error("useAuth outside AuthProvider");
  return ctx;
}
