// One live connection for the whole console while someone is signed in, plus the device status
// (from the socket, and polled as a fallback so the shell never shows stale state silently).
import { createContext, useContext, useEffect, useMemo, useState, type ReactNode } from "react";
import { api } from "../api/client";
import type { DeviceStatus, PatientBehaviour } from "../api/types";
import { useAuth } from "../auth";
import { LiveConnection, type FaultMessage, type LinkState } from "./LiveConnection";

interface LiveState {
  conn: LiveConnection;
  status: Partial<DeviceStatus>;
  link: LinkState;
  lastFault: FaultMessage | null;
  refreshStatus: () => Promise<void>;
  setStatus: (s: Partial<DeviceStatus>) => void;
  /** The simulated patient's behaviour, as the simulator reports it (null: no simulator answers). */
  simPatient: PatientBehaviour | null;
  setSimPatient: (b: PatientBehaviour | null) => void;
}

const LiveContext = createContext<LiveState | null>(null);

export function LiveProvider(props: { children: ReactNode }) {
  const conn = useMemo(() => new LiveConnection(), []);
  const [status, setStatusState] = useState<Partial<DeviceStatus>>({});
  const [link, setLink] = useState<LinkState>("closed");
  const [lastFault, setLastFault] = useState<FaultMessage | null>(null);
  const [simPatient, setSimPatient] = useState<PatientBehaviour | null>(null);
  const { user } = useAuth();
  const care = user?.role === "clinician" || user?.role === "trainee";

  const refreshStatus = useMemo(
    () => async () => {
      try {
        const { data, response } = await api.GET("/api/device/status");
        if (response.ok && data) {
          setStatusState((s) => ({ ...s, ...data }));
          if ("fault" in data && !data.fault) setLastFault(null); // reset: the fault is gone
        }
      } catch {
        /* the shell shows the link state; nothing else to do */
      }
    },
    [],
  );

  useEffect(() => {
    const offs = [
      conn.onStatus((s) => {
        setStatusState((old) => ({ ...old, ...s }));
        if ("fault" in s && !s.fault) setLastFault(null); // a reset fault no longer shows
      }),
      conn.onState(setLink),
      conn.onFault((f) => {
        setLastFault(f);
        void refreshStatus(); // the socket names the fault; the status carries its reason
      }),
    ];
    conn.start();
    void refreshStatus();
    const poll = window.setInterval(() => void refreshStatus(), 2000);
    return () => {
      window.clearInterval(poll);
      offs.forEach((off) => off());
      conn.stop();
    };
  }, [conn, refreshStatus]);

  // Which simulated patient is on the simulated orthosis, for the header (care roles only).
  useEffect(() => {
    if (!care) return;
    const load = () => {
      api
        .GET("/api/sim/status")
        .then(({ data, response }) => setSimPatient(response.ok && data?.patient_behaviour ? (data.patient_behaviour as PatientBehaviour) : null))
        .catch(() => setSimPatient(null));
    };
    load();
    const t = window.setInterval(load, 5000);
    return () => window.clearInterval(t);
  }, [care]);

  const value: LiveState = {
    conn,
    status,
    link,
    lastFault,
    refreshStatus,
    setStatus: (s) => setStatusState((old) => ({ ...old, ...s })),
    simPatient,
    setSimPatient,
  };
  return <LiveContext.Provider value={value}>{props.children}</LiveContext.Provider>;
}

export function useLive(): LiveState {
  const ctx = useContext(LiveContext);
  if (!ctx) throw new Error("useLive outside LiveProvider");
  return ctx;
}
