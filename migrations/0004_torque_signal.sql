-- Genu schema, version 4: the desired-torque signal of a torque-tracking session (CEP 2015 sec. 5.1),
-- as the JSON object the controller's SET_MODE takes ({"kind": "sine", "amplitude_nm": ...}).
ALTER TABLE sessions ADD COLUMN torque_signal_json TEXT;
