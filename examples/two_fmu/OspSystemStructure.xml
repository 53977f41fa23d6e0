<?xml version="1.0" encoding="utf-8"?>
<OspSystemStructure xmlns="http://opensimulationplatform.com/MSMI/OSPSystemStructure"
                    version="0.1">
  <BaseStepSize>0.1</BaseStepSize>
  <Simulators>
    <Simulator name="alloc" source="Allocator.fmu">
      <InitialValues>
        <InitialValue variable="l_main"><Real value="3.0"/></InitialValue>
        <InitialValue variable="l_bow"><Real value="45.0"/></InitialValue>
      </InitialValues>
    </Simulator>
    <Simulator name="ship" source="ThrusterShip.fmu">
      <InitialValues>
        <InitialValue variable="l_main"><Real value="3.0"/></InitialValue>
        <InitialValue variable="l_bow"><Real value="45.0"/></InitialValue>
      </InitialValues>
    </Simulator>
  </Simulators>
  <Connections>
    <VariableConnection>
      <Variable simulator="alloc" name="T[1]"/>
      <Variable simulator="ship" name="T[1]"/>
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="alloc" name="T[2]"/>
      <Variable simulator="ship" name="T[2]"/>
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="alloc" name="T[3]"/>
      <Variable simulator="ship" name="T[3]"/>
    </VariableConnection>
  </Connections>
</OspSystemStructure>
