-- Genu schema, version 6: where a variable-impedance session takes its gait progress from:
-- 'trajectory', the reference's own clock that the patient follows (CEP 2015 sec. 5.2), or 'online',
-- estimated from the knee angle and velocity for a patient who sets the pace (controller SET_MODE
-- gait_timing). Sessions recorded before this version followed the reference.
ALTER TABLE sessions ADD COLUMN gait_timing TEXT NOT NULL DEFAULT 'trajectory'
    CHECK (gait_timing IN ('trajectory', 'online'));
